//! End-to-end tests of the `bench` binary.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

fn bench(args: &[&str], cache: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bench"))
        .args(args)
        .env("BENCH_CACHE_DIR", cache)
        .output()
        .expect("the bench binary runs")
}

fn ok(args: &[&str], cache: &Path) -> String {
    let out = bench(args, cache);
    assert!(out.status.success(), "bench {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn stats_json(args: &[&str], cache: &Path) -> Value {
    serde_json::from_str(ok(args, cache).trim()).expect("stats --json prints one JSON object")
}

#[test]
fn every_subcommand_has_help() {
    let cache = tempfile::tempdir().unwrap();
    for args in [
        vec!["--help"],
        vec!["scenes", "--help"],
        vec!["scenes", "generate", "--help"],
        vec!["scenes", "stats", "--help"],
        vec!["scenes", "export", "--help"],
        vec!["scenes", "render", "--help"],
    ] {
        let text = ok(&args, cache.path());
        assert!(text.contains("Usage"), "{args:?}: {text}");
    }
    let out = bench(&["scenes", "stats"], cache.path());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--set heldout|train"));
}

/// The held-out set as the foundation issue specifies it, identical at 1 and 2 threads.
#[test]
fn heldout_stats_meet_the_spec_at_any_thread_count() {
    let cache = tempfile::tempdir().unwrap();
    let one = stats_json(&["--threads", "1", "scenes", "stats", "--set", "heldout", "--json"], cache.path());
    let two = stats_json(&["--threads", "2", "scenes", "stats", "--set", "heldout", "--json"], cache.path());
    assert_eq!(one, two, "stats depend on the thread count");
    let num = |k: &str| one[k].as_f64().unwrap_or_else(|| panic!("missing {k} in {one}"));
    assert_eq!(num("scenes"), 100.0);
    assert_eq!(num("frames_min"), 248.0);
    assert_eq!(num("frames_max"), 248.0);
    assert!((40.0..=150.0).contains(&num("agents_per_frame_mean")), "{one}");
    assert_eq!(num("log_collisions"), 0.0);
    assert!(num("ego_accel_abs_p99_mps2") <= 4.0);
    assert!(num("ego_speed_mps_mean") > 2.0 && num("ego_speed_mps_mean") < 15.0);
    for k in ["scenes_with_red_light_stop", "scenes_with_turn", "scenes_with_pedestrian_crossing"] {
        assert!(num(k) >= 15.0, "{k} = {} in {one}", num(k));
    }
    assert!(num("scenes_with_lane_change") >= 10.0, "{one}");
    assert_eq!(one["set_hash"].as_str().unwrap().len(), 64);
}

#[test]
fn export_then_stats_of_the_file_gives_the_same_hash() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("five.mcap");
    let file_s = file.to_str().unwrap();
    let msg = ok(&["scenes", "export", "--set", "heldout", "--count", "5", "--out", file_s], dir.path());
    assert!(msg.contains("wrote 5 scenes"), "{msg}");
    let generated = stats_json(&["scenes", "stats", "--set", "heldout", "--count", "5", "--json"], dir.path());
    let stored = stats_json(&["scenes", "stats", "--input", file_s, "--json"], dir.path());
    assert_eq!(generated["set_hash"], stored["set_hash"]);
    assert_eq!(generated["agents_per_frame_mean"], stored["agents_per_frame_mean"]);
    assert_eq!(stored["scenes"], 5);

    // A truncated copy is refused with the file named, and no panic.
    let cut = dir.path().join("cut.mcap");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out = bench(&["scenes", "stats", "--input", cut.to_str().unwrap(), "--json"], dir.path());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("cut.mcap") && err.contains("truncated"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn train_scenes_are_cached_on_disk() {
    let dir = tempfile::tempdir().unwrap();
    let out = ok(&["scenes", "generate", "--set", "train", "--count", "3"], dir.path());
    assert!(out.contains("train: 3 scenes, 744 frames"), "{out}");
    let cached: Vec<_> = std::fs::read_dir(dir.path().join("scenes")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(cached.len(), 1, "{cached:?}");
    let written = std::fs::metadata(&cached[0]).unwrap().modified().unwrap();
    let a = stats_json(&["scenes", "stats", "--set", "train", "--count", "3", "--json"], dir.path());
    assert_eq!(std::fs::metadata(&cached[0]).unwrap().modified().unwrap(), written);
    let b = stats_json(&["scenes", "stats", "--set", "train", "--count", "3", "--json", "--no-cache"], dir.path());
    assert_eq!(a["set_hash"], b["set_hash"], "cached and fresh scenes differ");
}

#[test]
fn render_writes_a_top_view() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("scene.svg");
    ok(
        &["scenes", "render", "--set", "heldout", "--index", "2", "--frame", "50", "--out", svg.to_str().unwrap()],
        dir.path(),
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("class=\"agent\""));
    let out =
        bench(&["scenes", "render", "--set", "heldout", "--index", "100", "--out", svg.to_str().unwrap()], dir.path());
    assert!(!out.status.success());
}
