//! `summary.json`: every planner's metrics per seed, and their mean and sample standard
//! deviation (ddof 1) over seeds, as the SoftCTRL paper reports them.
//!
//! Per seed, over the scenes of the set ("μ" values are normalised by the number of scenes, as
//! the paper does). A scene that ended in a planner error is a failed scene: it counts once in
//! `failure` and in `failed_scenes_unique`, and it is left out of every other metric (its few
//! simulated frames are no measurement of the planner), which are then taken over the
//! `scenes_scored` scenes that ran to their last frame. With none, those metrics are missing
//! (`null` in JSON), never zero: a planner that fails every scene cannot look best.

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use stats::interval::{iqms_with_intervals, metric_intervals, t_interval, Estimator, SeedCells};

use crate::results::SceneRow;

/// The level of every interval in `summary.json`.
pub const LEVEL: f64 = 0.95;
/// The seed of the bootstrap draws (fixed, so `summary.json` is the same on every run).
pub const BOOTSTRAP_SEED: u64 = 0xB007_5EED;
/// The keys that also get an interquartile mean over their (seed, scene) values: the per-scene
/// metrics with a continuous value (the IQM of a 0/1 indicator or a small count is 0 or 1, and
/// says nothing).
pub const IQM_KEYS: [&str; 4] = ["ade_m", "d2r_mean_m", "cl_frames", "acc_abs_mean_mps2"];

/// The keys of each planner's entry, with what each means (per seed).
pub const KEYS: [(&str, &str); 21] = [
    ("ade_m", "μ_ADE: mean over scenes of the scene's mean displacement to the log (frames 1…N−1), m"),
    ("d2r_mean_m", "μ_D2R: mean over scenes of the scene's mean distance to the logged path (first 80% of frames), m"),
    ("d2r_fail", "D2R(≥4 m): scenes where some scored frame is more than 4 m from the logged path"),
    ("cl_frames", "μ_CL: colliding frames of any type, summed over scenes, divided by the number of scenes"),
    ("cf_frames", "μ_CF: front-colliding frames per scene"),
    ("cr_frames", "μ_CR: rear-colliding frames per scene"),
    ("cs_frames", "μ_CS: side-colliding frames per scene"),
    ("cf_fail", "CF(≥1): scenes with at least one front collision"),
    ("cr_fail", "CR(≥1): scenes with at least one rear collision"),
    ("cs_fail", "CS(≥1): scenes with at least one side collision"),
    ("cl_fail", "CL(≥1): cf_fail + cr_fail + cs_fail (the paper sums the types)"),
    ("cl_at_fault_frames", "μ_CL_at_fault: colliding frames where the ego was at fault by nuPlan's rule, per scene"),
    ("cl_at_fault_fail", "CL_at_fault(≥1): scenes with at least one colliding frame where the ego was at fault"),
    ("off_road_fail", "off-road: scenes with some frame where a corner of the ego box is more than 0.3 m off the drivable area (lanes, drivable areas, road edges)"),
    ("ttc_fail", "TTC(<0.95 s): scenes with some frame whose time to collision at constant velocities is below 0.95 s"),
    ("acc_abs_mean_mps2", "μ_ACC: mean |acceleration| over all frames of all scenes, m/s²"),
    ("acc_over_2_pct", "ACC(≥2 m/s²): percentage of frames with |acceleration| ≥ 2 m/s²"),
    ("failure", "Failure: d2r_fail + cl_fail (the paper's D2R+CL) + planner_errors (a scene the planner failed on is a failure)"),
    ("failed_scenes_unique", "scenes with any failure (D2R, a collision, or a planner error), each counted once"),
    ("planner_errors", "scenes the planner failed on (error, panic, non-finite plan, over the step budget)"),
    ("scenes_scored", "scenes that ran to their last frame: every other metric but failure, failed_scenes_unique and planner_errors is taken over these"),
];

/// Metrics of one (planner, seed) unit over its scenes, keyed as [`KEYS`]. The means are over
/// the scenes without a planner error, and NaN (missing) when there is none.
pub fn seed_metrics(rows: &[SceneRow]) -> BTreeMap<String, f64> {
    let scored: Vec<&SceneRow> = rows.iter().filter(|r| r.error.is_none()).collect();
    let errors = (rows.len() - scored.len()) as f64;
    let n = scored.len() as f64;
    let mean = |total: f64| if scored.is_empty() { f64::NAN } else { total / n };
    let sum = |f: &dyn Fn(&SceneRow) -> f64| scored.iter().map(|r| f(r)).sum::<f64>();
    let count = |f: &dyn Fn(&SceneRow) -> bool| scored.iter().filter(|r| f(r)).count() as f64;
    let acc_frames = sum(&|r| r.metrics.acc_frames as f64);
    let (cf, cr, cs) =
        (count(&|r| r.metrics.cf_fail()), count(&|r| r.metrics.cr_fail()), count(&|r| r.metrics.cs_fail()));
    let d2r_fail = count(&|r| r.metrics.d2r_fail);
    // Share of acceleration frames; no scored scene leaves it missing, scored scenes too short to
    // have an acceleration leave it 0.
    let per_acc_frame = |total: f64| match (scored.is_empty(), acc_frames > 0.0) {
        (true, _) => f64::NAN,
        (false, true) => total / acc_frames,
        (false, false) => 0.0,
    };
    let mut m = BTreeMap::new();
    m.insert("ade_m".into(), mean(sum(&|r| r.metrics.ade_m)));
    m.insert("d2r_mean_m".into(), mean(sum(&|r| r.metrics.d2r_mean_m)));
    m.insert("d2r_fail".into(), d2r_fail);
    m.insert("cl_frames".into(), mean(sum(&|r| r.metrics.cl_frames() as f64)));
    m.insert("cf_frames".into(), mean(sum(&|r| r.metrics.cf_frames as f64)));
    m.insert("cr_frames".into(), mean(sum(&|r| r.metrics.cr_frames as f64)));
    m.insert("cs_frames".into(), mean(sum(&|r| r.metrics.cs_frames as f64)));
    m.insert("cf_fail".into(), cf);
    m.insert("cr_fail".into(), cr);
    m.insert("cs_fail".into(), cs);
    m.insert("cl_fail".into(), cf + cr + cs);
    m.insert("cl_at_fault_frames".into(), mean(sum(&|r| r.metrics.at_fault_frames as f64)));
    m.insert("cl_at_fault_fail".into(), count(&|r| r.metrics.at_fault_fail()));
    m.insert("ttc_fail".into(), count(&|r| r.metrics.ttc_fail()));
    m.insert("off_road_fail".into(), count(&|r| r.metrics.off_road_fail()));
    m.insert(
        "acc_abs_mean_mps2".into(),
        per_acc_frame(sum(&|r| r.metrics.acc_abs_mean_mps2 * r.metrics.acc_frames as f64)),
    );
    m.insert("acc_over_2_pct".into(), per_acc_frame(100.0 * sum(&|r| r.metrics.acc_over_2_frames as f64)));
    m.insert("failure".into(), d2r_fail + cf + cr + cs + errors);
    m.insert("failed_scenes_unique".into(), errors + count(&|r| r.metrics.failure() > 0));
    m.insert("planner_errors".into(), errors);
    m.insert("scenes_scored".into(), n);
    m
}

/// How each key of [`KEYS`] (in that order) is made from one seed's scenes, for the bootstrap:
/// its estimator and per-scene cells, so that `cells.total(estimator)` is the value
/// [`seed_metrics`] gives (but for a seed whose scored scenes have no acceleration frame at all,
/// where the per-frame shares are NaN here and 0 there).
pub fn seed_cells(rows: &[SceneRow]) -> Vec<(&'static str, Estimator, SeedCells)> {
    let scored = |r: &SceneRow| r.error.is_none();
    let of = |f: &dyn Fn(&SceneRow) -> (f64, f64)| {
        let (num, den) = rows.iter().map(f).unzip();
        SeedCells { num, den }
    };
    let mean_of = |f: fn(&SceneRow) -> f64| of(&move |r: &SceneRow| if scored(r) { (f(r), 1.0) } else { (0.0, 0.0) });
    let count_of = |f: fn(&SceneRow) -> bool| of(&move |r: &SceneRow| ((scored(r) && f(r)) as u8 as f64, 0.0));
    let per_frame = |f: fn(&SceneRow) -> f64| {
        of(&move |r: &SceneRow| if scored(r) { (f(r), r.metrics.acc_frames as f64) } else { (0.0, 0.0) })
    };
    use Estimator::{Ratio, Sum};
    KEYS.iter()
        .map(|(key, _)| {
            let (est, cells) = match *key {
                "ade_m" => (Ratio, mean_of(|r| r.metrics.ade_m)),
                "d2r_mean_m" => (Ratio, mean_of(|r| r.metrics.d2r_mean_m)),
                "d2r_fail" => (Sum, count_of(|r| r.metrics.d2r_fail)),
                "cl_frames" => (Ratio, mean_of(|r| r.metrics.cl_frames() as f64)),
                "cf_frames" => (Ratio, mean_of(|r| r.metrics.cf_frames as f64)),
                "cr_frames" => (Ratio, mean_of(|r| r.metrics.cr_frames as f64)),
                "cs_frames" => (Ratio, mean_of(|r| r.metrics.cs_frames as f64)),
                "cf_fail" => (Sum, count_of(|r| r.metrics.cf_fail())),
                "cr_fail" => (Sum, count_of(|r| r.metrics.cr_fail())),
                "cs_fail" => (Sum, count_of(|r| r.metrics.cs_fail())),
                "cl_fail" => (
                    Sum,
                    of(&|r: &SceneRow| {
                        let m = &r.metrics;
                        let n = m.cf_fail() as u8 + m.cr_fail() as u8 + m.cs_fail() as u8;
                        (if scored(r) { n as f64 } else { 0.0 }, 0.0)
                    }),
                ),
                "cl_at_fault_frames" => (Ratio, mean_of(|r| r.metrics.at_fault_frames as f64)),
                "cl_at_fault_fail" => (Sum, count_of(|r| r.metrics.at_fault_fail())),
                "ttc_fail" => (Sum, count_of(|r| r.metrics.ttc_fail())),
                "off_road_fail" => (Sum, count_of(|r| r.metrics.off_road_fail())),
                "acc_abs_mean_mps2" => {
                    (Ratio, per_frame(|r| r.metrics.acc_abs_mean_mps2 * r.metrics.acc_frames as f64))
                }
                "acc_over_2_pct" => (Ratio, per_frame(|r| 100.0 * r.metrics.acc_over_2_frames as f64)),
                "failure" => (Sum, of(&|r: &SceneRow| (if scored(r) { r.metrics.failure() as f64 } else { 1.0 }, 0.0))),
                "failed_scenes_unique" => {
                    (Sum, of(&|r: &SceneRow| ((!scored(r) || r.metrics.failure() > 0) as u8 as f64, 0.0)))
                }
                "planner_errors" => (Sum, of(&|r: &SceneRow| (!scored(r) as u8 as f64, 0.0))),
                "scenes_scored" => (Sum, of(&|r: &SceneRow| (scored(r) as u8 as f64, 0.0))),
                other => unreachable!("no cells for key {other}"),
            };
            (*key, est, cells)
        })
        .collect()
}

/// The per-scene value of `key` in `row`, for interquartile means and paired comparisons: NaN
/// where the scene ended in a planner error, except `failure` (such a scene is one failure).
/// Keys: `failure` (0–4), the indicators `cl_any` (some collision), `d2r_fail` and `passive`,
/// and `ade_m`, `d2r_mean_m`, `cl_frames` and `acc_abs_mean_mps2`.
pub fn scene_value(row: &SceneRow, key: &str) -> f64 {
    let m = &row.metrics;
    if row.error.is_some() {
        return if key == "failure" { 1.0 } else { f64::NAN };
    }
    match key {
        "failure" => m.failure() as f64,
        "cl_any" => (m.cl_frames() > 0) as u8 as f64,
        "d2r_fail" => m.d2r_fail as u8 as f64,
        "passive" => m.passive as u8 as f64,
        "ade_m" => m.ade_m,
        "d2r_mean_m" => m.d2r_mean_m,
        "cl_frames" => m.cl_frames() as f64,
        "acc_abs_mean_mps2" => m.acc_abs_mean_mps2,
        other => panic!("no per-scene value for key {other}"),
    }
}

/// One metric over seeds. Fields in alphabetical order, as `summary.json` has always listed them
/// ([`crate::manifest`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OverSeeds {
    /// The 95 % hierarchical bootstrap interval (seeds, then scenes within each).
    pub boot95: Option<[f64; 2]>,
    /// The interquartile mean over all (seed, scene) values, for [`IQM_KEYS`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iqm: Option<f64>,
    /// Its 95 % hierarchical bootstrap interval.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iqm95: Option<[f64; 2]>,
    /// Mean over the seeds where the metric exists; NaN (`null` in JSON) where it exists in none.
    #[serde(deserialize_with = "crate::manifest::nan_as_null::number")]
    pub mean: f64,
    /// The value of each seed, in seed order (NaN, `null` in JSON, where it is missing).
    #[serde(deserialize_with = "crate::manifest::nan_as_null::numbers")]
    pub per_seed: Vec<f64>,
    /// Sample standard deviation over those seeds (ddof 1); `None` with fewer than two.
    pub std: Option<f64>,
    /// The 95 % Student t interval of the mean over seeds (`None` with fewer than two seeds).
    pub t95: Option<[f64; 2]>,
}

/// Mean and sample std (ddof 1) of the finite values of `xs` (a missing metric is NaN), as
/// polars' `mean` and `std(1)` skip nulls in `reports`.
pub fn over_seeds(xs: Vec<f64>) -> OverSeeds {
    let (_, mean, std) = stats::interval::mean_sd(&xs);
    let t95 = t_interval(&xs, LEVEL).map(|i| [i.lo, i.hi]);
    OverSeeds { mean, std, per_seed: xs, t95, boot95: None, iqm: None, iqm95: None }
}

/// Whether `seeds` (one planner's rows per seed) are the same at every seed, scene by scene
/// (metrics and errors compared exactly, NaN equal to NaN): a deterministic planner, whose
/// copies are one measurement, not several. Needs two seeds or more.
pub fn identical_seeds(seeds: &[&[SceneRow]]) -> bool {
    seeds.len() > 1
        && seeds[1..]
            .iter()
            .all(|s| s.len() == seeds[0].len() && s.iter().zip(seeds[0]).all(|(a, b)| same_results(a, b)))
}

/// Whether two rows of one scene hold the same results: the same scene, error and metrics,
/// compared exactly (NaN equal to NaN, through their printed form).
pub fn same_results(a: &SceneRow, b: &SceneRow) -> bool {
    let key = |r: &SceneRow| format!("{}|{:?}|{:?}", r.scene_index, r.error, r.metrics);
    key(a) == key(b)
}

/// The planners of `order` whose seeds are identical ([`identical_seeds`]).
pub fn deterministic_planners(order: &[String], units: &[(String, u64, Vec<SceneRow>)]) -> Vec<String> {
    order
        .iter()
        .filter(|name| {
            let seeds: Vec<&[SceneRow]> = units.iter().filter(|u| &u.0 == *name).map(|u| u.2.as_slice()).collect();
            identical_seeds(&seeds)
        })
        .cloned()
        .collect()
}

/// The `planners` object of `summary.json`: for each planner (in the order given), each key over
/// its seeds (`units` holds (planner, seed, rows) in seed order), with its intervals (over one
/// seed's scenes for a planner of `deterministic`, [`deterministic_planners`]). Planners
/// are summarised in parallel; the numbers do not depend on the thread count.
pub fn planners_summary(
    order: &[String],
    units: &[(String, u64, Vec<SceneRow>)],
    deterministic: &[String],
) -> BTreeMap<String, crate::manifest::PlannerSummary> {
    let entries: Vec<crate::manifest::PlannerSummary> = order
        .par_iter()
        .map(|name| {
            let all: Vec<&[SceneRow]> = units.iter().filter(|u| &u.0 == name).map(|u| u.2.as_slice()).collect();
            let per_seed: Vec<BTreeMap<String, f64>> = all.iter().map(|r| seed_metrics(r)).collect();
            // A deterministic planner's copies are one measurement: its intervals are over the
            // scenes of one, and it has no interval over seeds.
            let deterministic = deterministic.contains(name);
            let rows = if deterministic { &all[..1] } else { &all[..] };
            let cells: Vec<Vec<(&str, Estimator, SeedCells)>> = rows.iter().map(|r| seed_cells(r)).collect();
            let by_key: Vec<(Estimator, Vec<SeedCells>)> =
                (0..KEYS.len()).map(|k| (cells[0][k].1, cells.iter().map(|c| c[k].2.clone()).collect())).collect();
            let metrics: Vec<(Estimator, &[SeedCells])> = by_key.iter().map(|(e, c)| (*e, c.as_slice())).collect();
            let boot = if rows.is_empty() {
                vec![None; KEYS.len()]
            } else {
                metric_intervals(&metrics, stats::RESAMPLES, BOOTSTRAP_SEED, LEVEL)
            };
            let iqm_values: Vec<Vec<Vec<f64>>> = IQM_KEYS
                .iter()
                .map(|key| rows.iter().map(|r| r.iter().map(|row| scene_value(row, key)).collect()).collect())
                .collect();
            let iqms = if rows.is_empty() {
                vec![(f64::NAN, None); IQM_KEYS.len()]
            } else {
                iqms_with_intervals(&iqm_values, stats::RESAMPLES, BOOTSTRAP_SEED, LEVEL)
            };
            let mut entry = crate::manifest::PlannerSummary::new();
            for (k, (key, _)) in KEYS.iter().enumerate() {
                let mut o = over_seeds(per_seed.iter().map(|m| m[*key]).collect());
                if deterministic {
                    o.t95 = None;
                }
                o.boot95 = boot[k].map(|i| [i.lo, i.hi]);
                if let Some(j) = IQM_KEYS.iter().position(|q| q == key) {
                    let (point, interval) = iqms[j];
                    o.iqm = point.is_finite().then_some(point);
                    o.iqm95 = interval.map(|i| [i.lo, i.hi]);
                }
                entry.insert(key.to_string(), o);
            }
            entry
        })
        .collect();
    order.iter().cloned().zip(entries).collect()
}

/// The columns of the console table that `bench run` prints when it ends: summary key, header.
pub const CONSOLE_COLUMNS: [(&str, &str); 9] = [
    ("ade_m", "ADE m"),
    ("d2r_mean_m", "D2R m"),
    ("d2r_fail", "D2R≥4"),
    ("cl_frames", "μCL"),
    ("cl_fail", "CL≥1"),
    ("acc_abs_mean_mps2", "ACC"),
    ("acc_over_2_pct", "ACC≥2 %"),
    ("failure", "Failure"),
    ("failed_scenes_unique", "failed scenes"),
];

/// The console table of the `planners` of a `summary.json` ([`planners_summary`]): a row per planner of `names`,
/// mean ± std over seeds of each of the [`CONSOLE_COLUMNS`] (`–` where the summary has none).
pub fn console_table(planners: &BTreeMap<String, crate::manifest::PlannerSummary>, names: &[String]) -> String {
    let mut out = format!("{:20}", "planner");
    for (_, h) in CONSOLE_COLUMNS {
        out += &format!(" {h:>16}");
    }
    out.push('\n');
    for n in names {
        out += &format!("{n:20}");
        for (k, _) in CONSOLE_COLUMNS {
            let v = planners.get(n).and_then(|m| m.get(k));
            out += &match (v.map(|o| o.mean).filter(|m| m.is_finite()), v.and_then(|o| o.std)) {
                (None, _) => format!(" {:>16}", "–"),
                (Some(mean), Some(sd)) => format!(" {:>16}", format!("{mean:.2} ± {sd:.2}")),
                (Some(mean), None) => format!(" {mean:>16.2}"),
            };
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_std_uses_ddof_one() {
        let s = over_seeds(vec![1.0, 2.0, 3.0]);
        assert_eq!(s.mean, 2.0);
        assert!((s.std.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(over_seeds(vec![5.0]).std, None);
    }

    #[test]
    fn the_console_table_has_a_row_per_planner_and_a_dash_where_a_value_is_missing() {
        let mut idm = crate::manifest::PlannerSummary::new();
        idm.insert("failure".into(), OverSeeds { std: Some(1.5), ..over_seeds(vec![72.0]) });
        idm.insert("ade_m".into(), over_seeds(vec![2.25]));
        idm.insert("d2r_mean_m".into(), over_seeds(vec![f64::NAN]));
        let planners = BTreeMap::from([("idm".to_string(), idm)]);
        let t = console_table(&planners, &["idm".to_string()]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 2);
        assert!(lines[0].starts_with("planner") && lines[0].contains("Failure"));
        assert!(lines[1].contains("72.00 ± 1.50") && lines[1].contains("2.25") && lines[1].contains('–'), "{t}");
    }

    fn row(i: usize, error: bool) -> SceneRow {
        let metrics = crate::metrics::SceneMetrics {
            ade_m: 1.0 + i as f64,
            d2r_mean_m: 0.5 * i as f64,
            d2r_fail: i.is_multiple_of(3),
            cf_frames: i % 2,
            cr_frames: 3 * (i % 4 == 1) as usize,
            cs_frames: (i % 5 == 2) as usize,
            acc_frames: 10 + i,
            acc_abs_mean_mps2: 0.1 * i as f64,
            acc_over_2_frames: i % 3,
            passive: i.is_multiple_of(4),
            ..Default::default()
        };
        SceneRow { scene_index: i, scene_id: format!("s{i}"), error: error.then(|| "broke".to_string()), metrics }
    }

    #[test]
    fn the_cells_of_every_key_make_the_seed_metric() {
        let rows: Vec<SceneRow> = (0..12).map(|i| row(i, i == 7)).collect();
        let metrics = seed_metrics(&rows);
        let cells = seed_cells(&rows);
        assert_eq!(cells.len(), KEYS.len());
        for (key, est, c) in cells {
            let (got, want) = (c.total(est), metrics[key]);
            assert!((got - want).abs() < 1e-12, "{key}: {got} from the cells, {want} from seed_metrics");
        }
    }

    #[test]
    fn summary_entries_carry_intervals_that_hold_the_mean() {
        let units: Vec<(String, u64, Vec<SceneRow>)> =
            (0..3).map(|s| ("p".to_string(), s, (0..20).map(|i| row(i + s as usize, false)).collect())).collect();
        let summary = |units: &[(String, u64, Vec<SceneRow>)]| {
            planners_summary(&["p".to_string()], units, &deterministic_planners(&["p".to_string()], units))
        };
        let out = summary(&units);
        for key in ["ade_m", "failure", "cl_frames"] {
            let e = &out["p"][key];
            for (k, interval) in [("t95", e.t95), ("boot95", e.boot95)] {
                let [lo, hi] = interval.unwrap();
                assert!(lo <= e.mean && e.mean <= hi, "{key} {k}: {lo} {} {hi}", e.mean);
                assert!(key != "ade_m" || lo < hi, "ade_m differs between seeds: {lo} {hi}");
            }
        }
        assert!(out["p"]["ade_m"].iqm.is_some() && out["p"]["failure"].iqm.is_none());
        // One seed: no t interval, a bootstrap one over scenes.
        let one = summary(&units[..1]);
        assert!(one["p"]["ade_m"].t95.is_none() && one["p"]["ade_m"].boot95.is_some());
        // Three identical seeds are one measurement: the intervals of one seed, no t interval.
        let same: Vec<(String, u64, Vec<SceneRow>)> =
            (0..3).map(|s| ("p".to_string(), s, units[0].2.clone())).collect();
        let copies = summary(&same);
        assert!(copies["p"]["ade_m"].t95.is_none());
        assert_eq!(copies["p"]["ade_m"].boot95, one["p"]["ade_m"].boot95);
        assert_eq!(deterministic_planners(&["p".to_string()], &same), vec!["p".to_string()]);
        assert!(deterministic_planners(&["p".to_string()], &units).is_empty());
        assert!(deterministic_planners(&["p".to_string()], &units[..1]).is_empty(), "one seed decides nothing");
    }
}
