//! Performance profiles of a small real run: shares counted by hand from the unit rows, bands
//! around them, and a planner that fails every scene never looking good.

use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};

mod common;

/// Fails every scene at its first frame.
struct Broken;

impl Planner for Broken {
    fn name(&self) -> &str {
        "broken"
    }
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, _: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Err(PlannerError::Failed { name: "broken".into(), reason: "on purpose".into() })
    }
}

#[test]
fn profiles_count_the_runs_under_each_threshold_and_errors_are_never_good() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let names: Vec<String> = ["log-replay", "constant-velocity", "broken"].map(String::from).to_vec();
    common::run_heldout(dir, 6, &[0, 1], &names, &|n| match n {
        "broken" => Ok(Box::new(Broken)),
        other => planners::create(other),
    });
    let run = harness::experiment::read_units(dir).unwrap();
    let metrics = reports::profiles::metrics();
    let profiles = reports::profiles::profiles(&run, &metrics);
    assert_eq!(profiles.len(), names.len() * metrics.len());
    assert_eq!(profiles, reports::profiles::profiles(&run, &metrics), "deterministic");
    let get = |planner: &str, key: &str| profiles.iter().find(|p| p.planner == planner && p.key == key).unwrap();
    // The log drives every scene perfectly.
    assert!(get("log-replay", "failure").points.iter().all(|p| p.share == 1.0));
    assert_eq!(get("log-replay", "ade_m").points[0].share, 1.0);
    // A planner error is one failure event and above every ADE and D2R threshold.
    let broken = get("broken", "failure");
    assert_eq!((broken.points[0].share, broken.points[1].share), (0.0, 1.0));
    for key in ["ade_m", "d2r_mean_m"] {
        assert!(get("broken", key).points.iter().all(|p| p.share == 0.0), "{key}");
    }
    // constant-velocity: the share at each ADE threshold is the count over its one seed's
    // scenes (it is deterministic), the curve never falls, and each band holds its share.
    let rows = run.rows("constant-velocity", 0).unwrap();
    let cv = get("constant-velocity", "ade_m");
    for p in &cv.points {
        let want = rows.iter().filter(|r| r.metrics.ade_m <= p.threshold).count() as f64 / rows.len() as f64;
        assert!((p.share - want).abs() < 1e-12, "ADE ≤ {}: {} vs {want}", p.threshold, p.share);
        let band = p.band.expect("a band");
        assert!(band.lo <= p.share && p.share <= band.hi, "{band:?} {}", p.share);
    }
    assert!(cv.points.windows(2).all(|w| w[0].share <= w[1].share));
    assert!(cv.points.first().unwrap().share < cv.points.last().unwrap().share, "the grid spans its ADEs");
    // The CSV has one line per point.
    let csv = reports::profiles::csv(&profiles);
    let points: usize = profiles.iter().map(|p| p.points.len()).sum();
    assert_eq!(csv.lines().count(), 1 + points);
    assert!(csv.contains("constant-velocity,ade_m,5,"), "{csv}");
}
