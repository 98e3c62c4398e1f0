//! `reports::report` on real runs of the baselines: the tables agree with `summary.json` (computed
//! without polars by `harness::summary`), and a golden test fixes the exact text of a small run.
//! Set `BLESS=1` to rewrite the golden files after an intended change.

use serde_json::Value;

mod common;
use common::run_baselines;

fn fmt2(v: &Value) -> String {
    v.as_f64().map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into())
}

#[test]
fn tables_agree_with_summary_json_and_each_other() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    run_baselines(dir, 6, &[0, 1, 2]);
    let wrote = reports::report(dir).unwrap();
    for f in ["summary.json", "tables.md", "tables.tex", "tables-standalone.tex", "tables.csv"] {
        assert!(wrote.contains(&dir.join(f)), "{f} not listed in {wrote:?}");
    }
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let md = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    let tex = std::fs::read_to_string(dir.join("tables.tex")).unwrap();
    let csv = std::fs::read_to_string(dir.join("tables.csv")).unwrap();
    // The baselines are deterministic: the same at every seed, so shown once.
    let once: Vec<&str> =
        summary["deterministic_planners"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(once, ["log-replay", "constant-velocity", "idm"]);
    let mut checked = 0;
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (planner, key, mean, std) = (f[1], f[2], f[4], f[5]);
        let Some(entry) = summary["planners"][planner].get(key) else {
            continue; // validator counts that summary.json does not carry
        };
        let want_mean = entry["mean"].as_f64().unwrap();
        let got: f64 = mean.parse().unwrap();
        assert!((got - want_mean).abs() <= 1e-9 * want_mean.abs().max(1.0), "{planner} {key}: {got} vs {want_mean}");
        let want_std = entry["std"].as_f64().unwrap();
        let got_std: f64 = std.parse().unwrap();
        assert!((got_std - want_std).abs() <= 1e-9 * want_std.abs().max(1.0), "{planner} {key} std");
        // The same numbers, rounded, in the markdown and the LaTeX: without a spread for a
        // deterministic planner.
        let (m, s) = (fmt2(&entry["mean"]), fmt2(&entry["std"]));
        if once.contains(&planner) {
            assert!(md.contains(&format!(" {m} |")) || md.contains(&format!(" **{m}** |")), "{planner} {key}: {m}");
            assert!(tex.contains(&format!("& {m}")) || tex.contains(&format!("\\textbf{{{m}}}")), "{planner} {key}");
        } else {
            assert!(md.contains(&format!("{m} ± {s}")), "{planner} {key}: {m} ± {s} not in tables.md");
            assert!(tex.contains(&format!("{m}}} $\\pm$ \\textbf{{{s}")) || tex.contains(&format!("{m} $\\pm$ {s}")));
        }
        // The intervals of summary.json in the CSV; none over seeds for a deterministic planner.
        let (t_lo, boot_lo) = (f[7], f[9]);
        assert_eq!(t_lo.is_empty(), once.contains(&planner) || entry["t95"].is_null(), "{planner} {key} t95");
        if let Some(lo) = entry["boot95"][0].as_f64() {
            assert!((boot_lo.parse::<f64>().unwrap() - lo).abs() <= 1e-9 * lo.abs().max(1.0));
        }
        checked += 1;
    }
    assert!(checked >= 3 * 14, "only {checked} cells compared");
    assert!(md.contains("‡ deterministic") && md.contains("| idm ‡ |"), "{md}");
    for f in ["compare.md", "compare.tex", "compare.csv", "claims.md"] {
        assert!(wrote.contains(&dir.join(f)), "{f} not listed in {wrote:?}");
    }
    // The rows follow the registry order of the run.
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| Planner")).take(3).collect();
    assert!(
        rows[0].starts_with("| log-replay")
            && rows[1].starts_with("| constant-velocity")
            && rows[2].starts_with("| idm")
    );
    // The plots, where a font exists for their text.
    match reports::plots::ensure_font() {
        Err(why) => eprintln!("skipping the plot checks: {why}"),
        Ok(()) => {
            for stem in ["failures", "actions", "worst-speed", "compare", "profiles"] {
                let svg = dir.join("plots").join(format!("{stem}.svg"));
                let png = dir.join("plots").join(format!("{stem}.png"));
                assert!(wrote.contains(&svg) && wrote.contains(&png), "{stem} not listed");
                let text = std::fs::read_to_string(&svg).unwrap();
                assert!(text.starts_with("<svg") && text.contains("constant-velocity"), "{stem}.svg");
                assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png");
            }
        }
    }
    // The baselines are deterministic: simulated at seed 0 only, the other seeds read its files.
    assert!(!harness::results::unit_files(dir, "idm", 2).0.exists());
    // A report of a run missing a unit says which one.
    std::fs::remove_file(harness::results::unit_files(dir, "idm", 0).0).unwrap();
    let err = reports::report(dir).unwrap_err().to_string();
    assert!(err.contains("idm seed 0"), "{err}");
}

#[test]
fn golden_tables_of_a_small_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    run_baselines(dir, 3, &[0]);
    reports::report(dir).unwrap();
    common::assert_golden(dir, &["tables.md", "tables.tex"]);
}

/// Fails every scene at its first frame.
struct Broken;

impl harness::Planner for Broken {
    fn name(&self) -> &str {
        "broken"
    }
    fn reset(&mut self, _: &[harness::SceneInfo], _: u64) -> Result<(), harness::PlannerError> {
        Ok(())
    }
    fn plan(&mut self, _: &[harness::EgoView<'_>]) -> Result<Vec<harness::Plan>, harness::PlannerError> {
        Err(harness::PlannerError::Failed { name: "broken".into(), reason: "on purpose".into() })
    }
}

#[test]
fn a_planner_that_fails_every_scene_is_marked_never_bold_and_has_no_metrics() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let names = vec!["idm".to_string(), "broken".to_string()];
    let make = |n: &str| -> Result<Box<dyn harness::Planner>, harness::PlannerError> {
        if n == "broken" {
            Ok(Box::new(Broken))
        } else {
            planners::create(n)
        }
    };
    common::run_heldout(dir, 3, &[0, 1], &names, &make);
    reports::report(dir).unwrap();
    let agg = reports::aggregate::aggregate(dir).unwrap();
    let stat = |p: &str, k: &str| agg.get(p, k).unwrap().clone();
    assert_eq!(stat("broken", "failure").mean, 3.0);
    assert_eq!(stat("broken", "failed_scenes_unique").mean, 3.0);
    assert_eq!(stat("broken", "scenes_scored").mean, 0.0);
    assert!(stat("broken", "ade_m").mean.is_nan(), "missing, never 0");
    assert!(stat("broken", "acc_abs_mean_mps2").mean.is_nan());
    assert_eq!(stat("idm", "scenes_scored").mean, 3.0);
    let md = std::fs::read_to_string(dir.join("tables.md")).unwrap();
    // Three tables with marks, then the interval tables (intervals, IQM) without.
    assert_eq!(md.lines().filter(|l| l.starts_with("| broken")).count(), 5, "{md}");
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| broken") && !l.contains(" [")).take(3).collect();
    for row in &rows {
        assert!(row.starts_with("| broken † ‡ |") && !row.contains("**"), "{row}");
    }
    assert!(rows[0].contains("| – |"), "missing metrics show as –: {}", rows[0]);
    assert!(md.contains("† broken: a planner error in 3.00 of 3.00 scenes per seed"), "{md}");
    // idm is the only ranked planner, so each of its cells is the best of its column.
    let idm = md.lines().find(|l| l.starts_with("| idm ‡ |")).unwrap();
    assert!(idm.matches("**").count() >= 2, "{idm}");
    let tex = std::fs::read_to_string(dir.join("tables.tex")).unwrap();
    assert!(tex.contains(r"broken$^\dagger$$^\ddagger$ & --") && !tex.contains("NaN"), "{tex}");
    let csv = std::fs::read_to_string(dir.join("tables.csv")).unwrap();
    assert!(csv.contains("closed-loop,broken,ade_m,μ_ADE (m),,,2,,,,,,,\n"), "{csv}");
    assert!(csv.contains("closed-loop,broken,failure,Failure,3,0,2,,,3,3,,,\n"), "{csv}");
    // summary.json holds the same: null metrics, errors counted as failures.
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!(summary["planners"]["broken"]["ade_m"]["mean"].is_null());
    assert_eq!(summary["planners"]["broken"]["failure"]["mean"], 3.0);
}
