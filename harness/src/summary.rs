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

use serde::Serialize;

use crate::results::SceneRow;

/// The keys of each planner's entry, with what each means (per seed).
pub const KEYS: [(&str, &str); 17] = [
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

/// One metric over seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OverSeeds {
    /// Mean over the seeds where the metric exists; NaN (`null` in JSON) where it exists in none.
    pub mean: f64,
    /// Sample standard deviation over those seeds (ddof 1); `None` with fewer than two.
    pub std: Option<f64>,
    /// The value of each seed, in seed order (NaN, `null` in JSON, where it is missing).
    pub per_seed: Vec<f64>,
}

/// Mean and sample std (ddof 1) of the finite values of `xs` (a missing metric is NaN), as
/// polars' `mean` and `std(1)` skip nulls in `reports`.
pub fn over_seeds(xs: Vec<f64>) -> OverSeeds {
    let present: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let n = present.len() as f64;
    let mean = if present.is_empty() { f64::NAN } else { present.iter().sum::<f64>() / n };
    let std = (present.len() > 1).then(|| (present.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    OverSeeds { mean, std, per_seed: xs }
}

/// The `planners` object of `summary.json`: for each planner (in the order given), each key over
/// its seeds (`units` holds (planner, seed, rows) in seed order).
pub fn planners_summary(
    order: &[String],
    units: &[(String, u64, Vec<SceneRow>)],
) -> serde_json::Map<String, serde_json::Value> {
    let mut out = serde_json::Map::new();
    for name in order {
        let per_seed: Vec<BTreeMap<String, f64>> =
            units.iter().filter(|u| &u.0 == name).map(|u| seed_metrics(&u.2)).collect();
        let mut entry = serde_json::Map::new();
        for (key, _) in KEYS {
            let xs: Vec<f64> = per_seed.iter().map(|m| m[key]).collect();
            entry.insert(key.to_string(), serde_json::to_value(over_seeds(xs)).expect("plain numbers"));
        }
        out.insert(name.clone(), serde_json::Value::Object(entry));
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
}
