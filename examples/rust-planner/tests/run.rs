//! The planner of this crate goes through bench's run and report like a built-in one.

#[test]
fn cruise_control_runs_next_to_the_built_in_planners() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_rust-planner-example"))
        .args(["--count", "3", "--out", out.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success());
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(tables.contains("| cruise-control |") && tables.contains("| idm |"), "{tables}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let ade = summary["planners"]["cruise-control"]["ade_m"]["mean"].as_f64().unwrap();
    assert!(ade > 0.0 && ade.is_finite());
    assert_eq!(summary["planners"]["cruise-control"]["planner_errors"]["mean"].as_f64(), Some(0.0));
}
