//! `compare.md` and `claims.md` of a small real run whose planners carry the paper's six method
//! names (rule planners with different settings stand in for them, so every claim is decided on
//! real closed-loop results), held to golden files; and the paired statistics on it agree with
//! the per-scene results. Set `BLESS=1` to rewrite the golden files after an intended change.

use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use planners::{IdmParams, IdmPlanner};

mod common;

/// A planner shown under another name.
struct Named(String, Box<dyn Planner>);

impl Planner for Named {
    fn name(&self) -> &str {
        &self.0
    }
    fn reset(&mut self, scenes: &[SceneInfo], seed: u64) -> Result<(), PlannerError> {
        self.1.reset(scenes, seed)
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        self.1.plan(views)
    }
}

fn stand_in(name: &str) -> Result<Box<dyn Planner>, PlannerError> {
    let idm = |f: fn(&mut IdmParams)| -> Box<dyn Planner> {
        let mut p = IdmParams::default();
        f(&mut p);
        Box::new(IdmPlanner::new(p))
    };
    let inner: Box<dyn Planner> = match name {
        "bc-perturb" => idm(|_| {}),
        "bptt" => idm(|p| p.headway_s = 2.5),
        "ppo" => planners::create("constant-velocity")?,
        "sac" => idm(|p| p.accel_mps2 = 3.0),
        "sac-exkl" => idm(|p| p.brake_mps2 = 3.0),
        "sac-imkl" => idm(|p| p.headway_s = 1.0),
        other => planners::create(other)?,
    };
    Ok(Box::new(Named(name.to_string(), inner)))
}

#[test]
fn golden_compare_and_claims_of_a_small_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let names: Vec<String> = ["log-replay", "bc-perturb", "bptt", "ppo", "sac", "sac-exkl", "sac-imkl"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    common::run_heldout(dir, 10, &[0, 1], &names, &stand_in);
    let wrote = reports::report(dir).unwrap();
    for name in ["compare.md", "claims.md"] {
        assert!(wrote.contains(&dir.join(name)), "{name} not written");
    }
    common::assert_golden(dir, &["compare.md", "claims.md"]);

    // The reference is bc-perturb, and the mean differences are those of the per-scene results.
    let run = harness::experiment::read_units(dir).unwrap();
    let c = reports::compare::compare(&run, &reports::compare::default_reference(&run.planners).unwrap()).unwrap();
    assert_eq!(c.reference, "bc-perturb");
    let ppo = &c.rows.iter().find(|(n, _)| n == "ppo").unwrap().1[0];
    let failures = |p: &str| -> f64 {
        run.rows(p, 0).unwrap().iter().map(|r| harness::summary::scene_value(r, "failure")).sum::<f64>()
    };
    let want = (failures("ppo") - failures("bc-perturb")) / 10.0;
    assert!((ppo.paired.mean_diff - want).abs() < 1e-12, "{} against {want}", ppo.paired.mean_diff);
    let csv = std::fs::read_to_string(dir.join("compare.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 5 * reports::compare::METRICS.len(), "{csv}");
    // An unknown reference is named.
    let err = reports::compare::compare(&run, "nosuch").unwrap_err();
    assert!(matches!(&err, reports::compare::CompareError::NoReference { reference, .. } if reference == "nosuch"));
    assert!(err.to_string().contains("nosuch"), "{err}");
}
