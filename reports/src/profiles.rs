//! Performance profiles, as rliable draws them for deep RL: for each planner and threshold τ,
//! the share of its (seed, scene) runs that score τ or better, with a 95 % hierarchical
//! bootstrap band (seeds, then scenes within each). A profile shows the whole distribution that
//! a mean folds into one number: two planners with the same mean Failure can differ in how many
//! scenes they get entirely right, or in how far they go wrong where they do.
//!
//! Three profiles: failure events per scene (at most k, for k = 0…4), μ_ADE and μ_D2R per scene
//! (at most τ m). A scene the planner failed on (a planner error) counts one failure event and is
//! above every ADE and D2R threshold: an error never looks like a good drive. A deterministic
//! planner is one measurement: its one seed's scenes.

use harness::experiment::FinishedRun;
use harness::summary::scene_value;

/// Bootstrap resamples of the bands: fewer than the tables' 10,000, since a band is drawn rather
/// than read to the second decimal, and sorting 57 thresholds' draws per planner is most of the
/// cost (10,000 took 0.5 s for 9 planners × 3 seeds × 100 scenes, `benches/statistics.rs`).
pub const PROFILE_RESAMPLES: usize = 2_000;
/// The fixed seed of the bands' bootstrap, so the profiles are deterministic.
pub const PROFILE_SEED: u64 = 0x9E0F_11E5;

/// One profile: the per-scene key of `harness::summary::scene_value`, its label, and its
/// thresholds.
#[derive(Clone, Debug)]
pub struct ProfileMetric {
    /// The per-scene key.
    pub key: &'static str,
    /// Axis label.
    pub label: &'static str,
    /// Thresholds, increasing.
    pub thresholds: Vec<f64>,
    /// Whether the values are counts (drawn as steps between the thresholds).
    pub counts: bool,
}

/// The three profiles drawn and written: failure events (0…4), μ_ADE (0–30 m by 1 m) and μ_D2R
/// (0–8 m by 0.4 m).
pub fn metrics() -> Vec<ProfileMetric> {
    let grid = |step: f64, n: usize| (0..=n).map(|i| i as f64 * step).collect();
    vec![
        ProfileMetric {
            key: "failure",
            label: "failure events per scene, at most",
            thresholds: grid(1.0, 4),
            counts: true,
        },
        ProfileMetric {
            key: "ade_m", label: "μ_ADE per scene (m), at most", thresholds: grid(1.0, 30), counts: false
        },
        ProfileMetric {
            key: "d2r_mean_m",
            label: "μ_D2R per scene (m), at most",
            thresholds: grid(0.4, 20),
            counts: false,
        },
    ]
}

/// One point of a profile: the threshold, the share of runs at or under it, and its band.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfilePoint {
    /// The threshold.
    pub threshold: f64,
    /// Share of (seed, scene) runs at or under it: the mean over seeds of each seed's share.
    pub share: f64,
    /// 95 % hierarchical bootstrap interval of the share.
    pub band: Option<stats::Interval>,
}

/// A planner's profile on one metric.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// Planner name.
    pub planner: String,
    /// The metric's key ([`ProfileMetric::key`]).
    pub key: &'static str,
    /// One point per threshold.
    pub points: Vec<ProfilePoint>,
}

/// The profiles of every planner of `run` on every metric of `metrics`, planners in table order,
/// with their bands ([`stats::interval::profile_shares`], [`PROFILE_RESAMPLES`] resamples shared by
/// a planner's thresholds).
pub fn profiles(run: &FinishedRun, metrics: &[ProfileMetric]) -> Vec<Profile> {
    let widths: Vec<usize> = metrics.iter().map(|m| m.thresholds.len()).collect();
    let mut out = Vec::new();
    for planner in &run.planners {
        let Some(seeds) = crate::compare::seed_rows(run, planner) else { continue };
        // Each scene's bin per metric: the first threshold it is at or under; a missing value
        // (a planner error) is above every threshold.
        let bins: Vec<Vec<u32>> = seeds
            .iter()
            .map(|rows| {
                rows.iter()
                    .flat_map(|r| {
                        metrics.iter().map(move |m| {
                            let v = scene_value(r, m.key);
                            let above = m.thresholds.len();
                            (if v.is_nan() {
                                above
                            } else {
                                m.thresholds.iter().position(|&t| v <= t).unwrap_or(above)
                            }) as u32
                        })
                    })
                    .collect()
            })
            .collect();
        let mut shares =
            stats::interval::profile_shares(&bins, &widths, PROFILE_RESAMPLES, PROFILE_SEED, harness::summary::LEVEL)
                .into_iter();
        for m in metrics {
            let points = m
                .thresholds
                .iter()
                .zip(shares.by_ref())
                .map(|(&threshold, (share, band))| ProfilePoint { threshold, share, band })
                .collect();
            out.push(Profile { planner: planner.clone(), key: m.key, points });
        }
    }
    out
}

/// `profiles.csv`: one line per (planner, metric, threshold) with the share and its band.
pub fn csv(profiles: &[Profile]) -> String {
    let mut out = String::from("planner,metric,threshold,share,lo,hi\n");
    let f = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    for p in profiles {
        for pt in &p.points {
            out.push_str(&format!(
                "{},{},{},{},{},{}\n",
                crate::tables::csv_field(&p.planner),
                p.key,
                pt.threshold,
                pt.share,
                f(pt.band.map(|b| b.lo)),
                f(pt.band.map(|b| b.hi))
            ));
        }
    }
    out
}
