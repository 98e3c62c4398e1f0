//! End-to-end tests of the `bench` binary.

use std::path::{Path, PathBuf};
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
        vec!["scenes", "import", "--help"],
        vec!["run", "--help"],
        vec!["score", "--help"],
        vec!["report", "--help"],
        vec!["train", "--help"],
        vec!["export", "--help"],
        vec!["sweep", "--help"],
        vec!["perf", "--help"],
    ] {
        let text = ok(&args, cache.path());
        assert!(text.contains("Usage"), "{args:?}: {text}");
    }
    let out = bench(&["scenes", "stats"], cache.path());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--set heldout|train"));
    // A planner that is not available fails at once and leaves no run directory behind.
    let run_dir = cache.path().join("nosuch");
    let out = bench(&["run", "--planners", "idm,nosuch", "--out", run_dir.to_str().unwrap()], cache.path());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown planner"));
    assert!(!run_dir.exists());
}

/// `bench perf --json` measures the layers asked for and reports the others as null; an unknown
/// layer is refused by name.
#[test]
fn perf_measures_the_layers_asked_for() {
    let cache = tempfile::tempdir().unwrap();
    let r = stats_json(
        &["perf", "--json", "--count", "2", "--layers", "sim,obs", "--passes", "1", "--threads", "1"],
        cache.path(),
    );
    assert_eq!(r["scenes"], 2);
    assert_eq!(r["threads"], 1);
    assert!(r["cores"].as_u64().unwrap() >= 1);
    assert!(r["scene_steps"].as_u64().unwrap() > 400, "two whole scenes: {r}");
    let (sim, obs) = (r["sim_steps_per_s"].as_f64().unwrap(), r["obs_steps_per_s"].as_f64().unwrap());
    assert!(sim > 0.0 && obs > 0.0, "{r}");
    assert_eq!(r["sim_steps_per_s_per_thread"].as_f64(), Some(sim));
    assert!(r["sim_lockstep_steps_per_s"].as_f64().unwrap() >= sim, "the lockstep is part of each pass: {r}");
    assert!(r["reactive_lockstep_steps_per_s"].is_null(), "reactive was not asked for: {r}");
    assert!(r["inference_steps_per_s"].is_null(), "inference was not asked for: {r}");
    let out = bench(&["perf", "--count", "1", "--layers", "sim,physics"], cache.path());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown perf layer \"physics\""));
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

#[test]
fn baselines_on_the_heldout_set() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let text = ok(
        &[
            "run",
            "--planners",
            "log-replay,constant-velocity,idm",
            "--seeds",
            "1",
            "--scenes",
            "heldout",
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(text.contains("log-replay") && text.contains("summary.json"), "{text}");
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let get =
        |p: &str, k: &str| summary["planners"][p][k]["mean"].as_f64().unwrap_or_else(|| panic!("{p}.{k} in {summary}"));
    for k in
        ["ade_m", "d2r_mean_m", "d2r_fail", "cl_frames", "cl_fail", "failure", "failed_scenes_unique", "planner_errors"]
    {
        assert_eq!(get("log-replay", k), 0.0, "log-replay {k}");
    }
    assert!(get("constant-velocity", "failure") > 0.0);
    assert!(get("idm", "failure") > 0.0);
    assert_ne!(summary["planners"]["idm"], summary["planners"]["constant-velocity"]);
    assert_eq!(summary["manifest"]["scenes"]["count"], 100);
    for unit in ["log-replay-seed0", "constant-velocity-seed0", "idm-seed0"] {
        assert!(out.join("units").join(format!("{unit}.scenes.parquet")).exists());
        assert!(out.join("units").join(format!("{unit}.frames.parquet")).exists());
    }
    // The run ends with its report; `bench report` alone writes the same files again.
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(tables.contains("| idm |"), "{tables}");
    std::fs::remove_file(out.join("tables.md")).unwrap();
    let listed = ok(&["report", out.to_str().unwrap()], dir.path());
    for f in ["summary.json", "tables.md", "tables.tex", "tables.csv"] {
        assert!(listed.contains(f), "{f} not listed: {listed}");
    }
    assert_eq!(std::fs::read_to_string(out.join("tables.md")).unwrap(), tables);
}

#[test]
fn a_killed_run_resumes_to_the_same_results() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let args = |out: &Path| -> Vec<String> {
        [
            "run",
            "--planners",
            "constant-velocity,idm",
            "--seeds",
            "2",
            "--scenes",
            "heldout",
            "--count",
            "12",
            "--out",
            out.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_bench")).args(args(&a)).env("BENCH_CACHE_DIR", dir.path()).spawn().unwrap();
    let first = a.join("units").join("constant-velocity-seed0.scenes.parquet");
    let started = std::time::Instant::now();
    while !first.exists() && started.elapsed() < std::time::Duration::from_secs(120) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(first.exists(), "the first unit never finished");
    let resumed_args: Vec<String> = args(&a);
    let argv: Vec<&str> = resumed_args.iter().map(String::as_str).collect();
    ok(&argv, dir.path());
    let fresh_args: Vec<String> = args(&b);
    let argv: Vec<&str> = fresh_args.iter().map(String::as_str).collect();
    ok(&argv, dir.path());
    let read = |d: &Path| -> Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    assert_eq!(read(&a)["planners"], read(&b)["planners"]);
    for unit in ["constant-velocity-seed0", "idm-seed0"] {
        let f = format!("units/{unit}.scenes.parquet");
        assert_eq!(std::fs::read(a.join(&f)).unwrap(), std::fs::read(b.join(&f)).unwrap(), "{unit} differs");
    }
    // Deterministic planners run at their first seed only.
    assert!(!a.join("units/idm-seed1.scenes.parquet").exists() && !b.join("units/idm-seed1.scenes.parquet").exists());
}

#[test]
fn reactive_agents_through_the_cli_run_score_report_and_refuse_a_mixed_directory() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("reactive");
    let out_s = out.to_str().unwrap();
    let common = ["run", "--planners", "log-replay,idm", "--seeds", "1", "--count", "3", "--out", out_s];
    ok(&[&common[..], &["--agents", "reactive"]].concat(), dir.path());
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["simulator"]["agents"], "reactive");
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in ["cl_at_fault_fail", "cl_at_fault_frames", "off_road_fail", "ttc_fail"] {
        assert!(summary["planners"]["idm"][key]["mean"].is_number(), "{key} in summary.json");
    }
    assert_eq!(summary["planners"]["log-replay"]["cl_fail"]["mean"], 0.0, "log replay among reactive agents");
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(tables.contains("CL_at_fault(≥1)") && tables.contains("off-road") && tables.contains("TTC(<0.95 s)"));
    // The same directory with log-replayed agents is another run: refused, naming the simulator.
    let mixed = bench(&[&common[..], &["--agents", "log"]].concat(), dir.path());
    assert!(!mixed.status.success());
    assert!(String::from_utf8_lossy(&mixed.stderr).contains("simulator"), "{}", String::from_utf8_lossy(&mixed.stderr));
    // A trajectory scored against reactive agents: the logged ego's own path collides with nothing.
    let scene = scenarios::generated::generate(scenarios::generated::Split::Heldout, 1).unwrap();
    let f = dir.path().join("log.json");
    let xs: Vec<f64> = scene.frames.iter().map(|fr| fr.ego.position.x).collect();
    let ys: Vec<f64> = scene.frames.iter().map(|fr| fr.ego.position.y).collect();
    let yaws: Vec<f64> = scene.frames.iter().map(|fr| fr.ego.yaw_rad).collect();
    std::fs::write(&f, serde_json::json!({"x": xs, "y": ys, "yaw": yaws}).to_string()).unwrap();
    let scored: Value = serde_json::from_str(&ok(
        &["score", "--scene", "1", "--trajectory", f.to_str().unwrap(), "--agents", "reactive", "--json"],
        dir.path(),
    ))
    .unwrap();
    let frames = scored["frames"].as_array().unwrap();
    assert!(frames
        .iter()
        .all(|fr| fr["collision"] == "none" && fr["collision_class"].is_null() && fr["at_fault"] == false));
    assert_eq!(scored["summary"]["failure"], 0);
}

#[test]
fn score_a_given_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scenarios::generated::generate(scenarios::generated::Split::Heldout, 3).unwrap();
    let write = |name: &str, shift: f64| {
        let f = dir.path().join(name);
        let (mut x, mut y, mut yaw) = (vec![], vec![], vec![]);
        for fr in &scene.frames {
            let left = scenarios::Point::from_heading(fr.ego.yaw_rad).perp_left();
            x.push(fr.ego.position.x + left.x * shift);
            y.push(fr.ego.position.y + left.y * shift);
            yaw.push(fr.ego.yaw_rad);
        }
        std::fs::write(&f, serde_json::json!({"x": x, "y": y, "yaw": yaw}).to_string()).unwrap();
        f
    };
    let run = |f: &Path| -> Value {
        serde_json::from_str(&ok(
            &["score", "--scenes", "heldout", "--scene", "3", "--trajectory", f.to_str().unwrap(), "--json"],
            dir.path(),
        ))
        .unwrap()
    };
    let log = run(&write("log.json", 0.0));
    let frames = log["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 248);
    assert!(frames.iter().all(|f| f["collision"] == "none" && f["displacement_m"] == 0.0));
    assert_eq!(frames[197]["d2r_m"], 0.0);
    assert!(frames[198]["d2r_m"].is_null(), "only the first 80% (198 frames) are scored");
    assert_eq!(log["summary"]["failure"], 0);
    let shifted = run(&write("left.json", 1.0));
    for f in shifted["frames"].as_array().unwrap() {
        assert!((f["displacement_m"].as_f64().unwrap() - 1.0).abs() < 1e-6);
        if let Some(d) = f["d2r_m"].as_f64() {
            assert!(d <= 1.0 + 1e-6 && d > 0.0, "d2r {d}");
        }
    }
    let bad = write("short.json", 0.0);
    let text = std::fs::read_to_string(&bad).unwrap().replacen("[", "[1.0,", 1);
    std::fs::write(&bad, text).unwrap();
    let out =
        bench(&["score", "--scenes", "heldout", "--scene", "3", "--trajectory", bad.to_str().unwrap()], dir.path());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("248 frames"));
}

#[test]
fn runs_are_identical_at_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: &str, out: &str| {
        let out = dir.path().join(out);
        ok(
            &[
                "--threads",
                threads,
                "run",
                "--planners",
                "idm",
                "--seeds",
                "1",
                "--scenes",
                "heldout",
                "--count",
                "6",
                "--out",
                out.to_str().unwrap(),
            ],
            dir.path(),
        );
        out
    };
    let (one, two) = (run("1", "one"), run("2", "two"));
    for f in ["units/idm-seed0.scenes.parquet", "units/idm-seed0.frames.parquet"] {
        assert_eq!(
            std::fs::read(one.join(f)).unwrap(),
            std::fs::read(two.join(f)).unwrap(),
            "{f} depends on the thread count"
        );
    }
}

#[test]
fn baselines_on_the_real_lyft_sample() {
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/l5kit-sample/single_scene.zarr");
    if !sample.exists() {
        eprintln!("skipping: {} is absent (the shared test data is not part of a clone)", sample.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("lyft");
    let source = format!("l5kit:{}", sample.parent().unwrap().display());
    ok(
        &["run", "--planners", "baselines", "--seeds", "1", "--scenes", &source, "--out", out.to_str().unwrap()],
        dir.path(),
    );
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let get = |p: &str, k: &str| summary["planners"][p][k]["mean"].as_f64().unwrap();
    assert_eq!(get("log-replay", "failure"), 0.0);
    assert_eq!(get("log-replay", "ade_m"), 0.0);
    assert!(get("constant-velocity", "ade_m") > 1.0);
    assert!(get("idm", "ade_m") > 1.0);
    let stats = stats_json(&["scenes", "stats", "--input", &source, "--json"], dir.path());
    assert_eq!(stats["scenes"], 1);
    assert_eq!(stats["frames_max"], 248);
    assert_eq!(stats["log_collisions"], 0);
    assert_eq!(stats["agent_rows"], 20802);
    assert_eq!(stats["tracks"], 1653);
    // Imported to MCAP, the scene reads back unchanged.
    let mcap = dir.path().join("lyft.mcap");
    ok(
        &[
            "scenes",
            "import",
            "--format",
            "l5kit",
            "--input",
            sample.to_str().unwrap(),
            "--out",
            mcap.to_str().unwrap(),
        ],
        dir.path(),
    );
    let stored = stats_json(&["scenes", "stats", "--input", mcap.to_str().unwrap(), "--json"], dir.path());
    assert_eq!(stored["set_hash"], stats["set_hash"]);
}

/// The Waymo and Argoverse 2 samples through `bench scenes stats`, `import` and `run`: stats
/// straight from the source agree with stats of the imported MCAP file, and the baselines run.
#[test]
fn waymo_and_av2_samples_through_the_cli() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    let sources = [
        ("waymo", data.join("waymo-motion/motion_data_one_scenario.tfrecord"), 91, 83, 199),
        ("av2", data.join("av2-forecasting/0a1e6f0a-1817-4a98-b02e-db8c9327d151"), 110, 58, 71),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (format, path, frames, tracks, lanes) in sources {
        if !path.exists() {
            eprintln!("skipping {format}: {} is absent (the shared test data is not part of a clone)", path.display());
            continue;
        }
        let input = path.to_str().unwrap();
        let stats = stats_json(&["scenes", "stats", "--format", format, "--input", input, "--json"], dir.path());
        assert_eq!(stats["scenes"], 1, "{format}");
        assert_eq!(stats["frames_max"], frames, "{format}");
        assert_eq!(stats["tracks"], tracks, "{format}");
        assert_eq!(stats["lanes"], lanes, "{format}");
        let mcap = dir.path().join(format!("{format}.mcap"));
        ok(&["scenes", "import", "--format", format, "--input", input, "--out", mcap.to_str().unwrap()], dir.path());
        let stored = stats_json(&["scenes", "stats", "--input", mcap.to_str().unwrap(), "--json"], dir.path());
        assert_eq!(stored["set_hash"], stats["set_hash"], "{format}");
        let out = dir.path().join(format!("{format}-run"));
        let source = format!("{format}:{input}");
        ok(
            &["run", "--planners", "baselines", "--seeds", "1", "--scenes", &source, "--out", out.to_str().unwrap()],
            dir.path(),
        );
        let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["planners"]["log-replay"]["ade_m"]["mean"].as_f64(), Some(0.0), "{format}");
        assert_eq!(summary["planners"]["log-replay"]["failure"]["mean"].as_f64(), Some(0.0), "{format}");
    }
    let bad = bench(&["scenes", "stats", "--format", "nuplan", "--input", "x", "--json"], dir.path());
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected l5kit, waymo or av2"));
}

/// A run split into 3 shards in separate processes (index from the flag, from Slurm's and from
/// Kubernetes' variables) merges into exactly the unsharded run; merging again changes nothing.
#[test]
fn three_shards_merge_into_the_unsharded_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base =
        ["run", "--planners", "baselines", "--seeds", "2", "--scenes", "heldout", "--count", "6", "--scene-block", "2"];
    let with = |extra: &[&str]| -> Vec<String> { base.iter().chain(extra).map(|s| s.to_string()).collect() };
    let path = |name: &str| d.join(name).to_str().unwrap().to_string();
    let whole = with(&["--out", &path("whole")]);
    ok(&whole.iter().map(String::as_str).collect::<Vec<_>>(), d);
    let env_cases: [(&str, Option<(&str, &str)>); 3] = [
        ("--shard 0/3", None),
        ("--shards 3", Some(("SLURM_ARRAY_TASK_ID", "1"))),
        ("--shards 3", Some(("JOB_COMPLETION_INDEX", "2"))),
    ];
    for (i, (flag, env)) in env_cases.iter().enumerate() {
        let mut args = with(&["--out", &path(&format!("shard-{i}"))]);
        args.extend(flag.split(' ').map(str::to_string));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_bench"));
        cmd.env("BENCH_CACHE_DIR", d).args(&args).env_remove("SLURM_ARRAY_TASK_ID").env_remove("JOB_COMPLETION_INDEX");
        if let Some((k, v)) = env {
            cmd.env(k, v);
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains(&format!("shard {i}/3")) && text.contains("bench merge"), "{text}");
        assert!(!d.join(format!("shard-{i}")).join("summary.json").exists(), "a shard alone is not a whole run");
    }
    // Without every shard the merge names what is missing.
    let err = bench(&["merge", &path("shard-0"), &path("shard-1"), "--out", &path("partial")], d);
    assert!(!err.status.success());
    assert!(
        String::from_utf8_lossy(&err.stderr).contains("in none of the inputs"),
        "{}",
        String::from_utf8_lossy(&err.stderr)
    );
    let merge =
        |out: &str| ok(&["merge", &path("shard-0"), &path("shard-1"), &path("shard-2"), "--out", &path(out)], d);
    merge("merged");
    for f in ["tables.md", "tables.tex", "tables.csv"] {
        assert_eq!(
            std::fs::read_to_string(d.join("merged").join(f)).unwrap(),
            std::fs::read_to_string(d.join("whole").join(f)).unwrap(),
            "{f} of the merged shards differs from the unsharded run"
        );
    }
    let planners = |run: &str| -> Value {
        let s: Value =
            serde_json::from_str(&std::fs::read_to_string(d.join(run).join("summary.json")).unwrap()).unwrap();
        s["planners"].clone()
    };
    assert_eq!(planners("merged"), planners("whole"));
    // Merging the same inputs again gives the same files.
    let before = std::fs::read(d.join("merged/units/idm-seed0.frames.parquet")).unwrap();
    merge("merged");
    assert_eq!(std::fs::read(d.join("merged/units/idm-seed0.frames.parquet")).unwrap(), before);
    assert_eq!(
        std::fs::read(d.join("merged/units/idm-seed0.frames.parquet")).unwrap(),
        std::fs::read(d.join("whole/units/idm-seed0.frames.parquet")).unwrap()
    );
    // Runs on another scene set do not merge.
    ok(&["run", "--planners", "idm", "--seeds", "1", "--count", "4", "--out", &path("other")], d);
    let err = bench(&["merge", &path("whole"), &path("other"), "--out", &path("bad")], d);
    assert!(
        String::from_utf8_lossy(&err.stderr).contains("scenes differs"),
        "{}",
        String::from_utf8_lossy(&err.stderr)
    );
}

/// The Python example planner through `bench run`: its rows appear in the tables next to idm.
#[test]
fn a_python_planner_runs_through_exec() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = std::env::var_os("BENCH_PYTHON").map(PathBuf::from).unwrap_or_else(|| root.join(".venv/bin/python"));
    if !Command::new(&python).args(["-c", "import bench_planner"]).output().is_ok_and(|o| o.status.success()) {
        eprintln!("skipping: {} has no bench_planner package (scripts/test.sh installs it)", python.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("py");
    let serve = |example: &str| format!("exec:{} -m bench_planner {}", python.display(), root.join(example).display());
    let (cruise, stopper) = (serve("examples/python/cruise.py"), serve("examples/python/stopper.py"));
    let planners = format!("idm,{cruise}");
    let text = ok(
        &[
            "run",
            "--planners",
            &planners,
            "--planners",
            &stopper,
            "--seeds",
            "1",
            "--scenes",
            "heldout",
            "--count",
            "3",
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    // Two exec: planners in one run, each tabulated under the name it gave in its handshake.
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for name in ["python-cruise", "python-lane-idm"] {
        assert!(text.contains(name), "{text}");
        let row = tables
            .lines()
            .find(|l| l.starts_with(&format!("| {name} |")))
            .unwrap_or_else(|| panic!("no {name} row:\n{tables}"));
        assert!(row.contains(" ± – |"), "{row}");
        assert_eq!(
            summary["planners"][name]["planner_errors"]["mean"].as_f64(),
            Some(0.0),
            "{}",
            summary["planner_failures"]
        );
        assert!(summary["planners"][name]["ade_m"]["mean"].as_f64().unwrap() > 0.0);
    }
    assert!(!tables.contains("| exec:"), "no row under its command:\n{tables}");
}

#[test]
fn learned_planners_train_first_then_run_report_and_export() {
    let dir = tempfile::tempdir().unwrap();
    let (models, out) = (dir.path().join("models"), dir.path().join("run"));
    let (models_s, out_s) = (models.to_str().unwrap(), out.to_str().unwrap());
    let run = |out: &str| {
        ok(
            &[
                "run",
                "--planners",
                "idm,all",
                "--profile",
                "smoke",
                "--models",
                models_s,
                "--seeds",
                "2",
                "--count",
                "2",
                "--out",
                out,
            ],
            dir.path(),
        )
    };
    let text = run(out_s);
    for planner in ["bc-perturb", "bptt", "ppo", "sac", "sac-exkl", "sac-imkl"] {
        for seed in 0..2 {
            let said = format!("{planner} seed {seed} (smoke profile): no checkpoint yet; training it first");
            assert!(text.contains(&said), "{text}");
            assert!(models.join(format!("{planner}-smoke-seed{seed}.safetensors")).exists());
            assert!(out.join(format!("training/{planner}-smoke-seed{seed}.json")).exists());
        }
    }
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    for planner in ["bc-perturb", "bptt", "ppo", "sac", "sac-exkl", "sac-imkl"] {
        assert!(tables.lines().any(|l| l.starts_with(&format!("| {planner} "))), "{planner} row missing: {tables}");
    }
    assert!(out.join("plots/training.svg").exists() && out.join("plots/training.png").exists());
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    let sha = manifest["checkpoints"]["bc-perturb"]["1"]["weights_sha256"].as_str().unwrap();
    assert_eq!(sha.len(), 64);
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();

    // Again: the checkpoints are reused (nothing trained) and the results are the same.
    let again_dir = dir.path().join("again");
    let text = run(again_dir.to_str().unwrap());
    assert!(!text.contains("training it first"), "{text}");
    let again: Value = serde_json::from_str(&std::fs::read_to_string(again_dir.join("summary.json")).unwrap()).unwrap();
    let first: Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(first["planners"], again["planners"]);
    let text = ok(
        &["train", "--planners", "bc-perturb", "--seed-list", "0", "--profile", "smoke", "--models", models_s],
        dir.path(),
    );
    assert!(text.contains("a matching checkpoint exists; skipped"), "{text}");

    // The checkpoint as TorchScript runs as a planner.
    let pt = dir.path().join("bc0.pt");
    ok(
        &[
            "export",
            "--planner",
            "bc-perturb",
            "--seed",
            "0",
            "--profile",
            "smoke",
            "--models",
            models_s,
            "--out",
            pt.to_str().unwrap(),
        ],
        dir.path(),
    );
    let ts = dir.path().join("ts");
    let name = format!("torchscript:{}", pt.display());
    ok(&["run", "--planners", &name, "--seeds", "1", "--count", "1", "--out", ts.to_str().unwrap()], dir.path());
    let tables = std::fs::read_to_string(ts.join("tables.md")).unwrap();
    assert!(tables.contains("| torchscript:"), "{tables}");

    // A damaged weights file no longer matches its manifest: it is trained again, to the same
    // weights (training is deterministic for a seed and thread count).
    let w = models.join("bc-perturb-smoke-seed0.safetensors");
    let mut bytes = std::fs::read(&w).unwrap();
    let n = bytes.len();
    bytes[n - 1] ^= 1;
    std::fs::write(&w, &bytes).unwrap();
    let retrained = bench(
        &["train", "--planners", "bc-perturb", "--seed-list", "0", "--profile", "smoke", "--models", models_s],
        dir.path(),
    );
    assert!(retrained.status.success(), "{}", String::from_utf8_lossy(&retrained.stderr));
    let text = String::from_utf8(retrained.stdout).unwrap();
    assert!(!text.contains("skipped"), "{text}");
    // Not on a terminal, the progress bar is hidden and each curve point is a line instead.
    let log = String::from_utf8_lossy(&retrained.stderr);
    assert!(log.contains("bc-perturb seed 0: step 0/") && log.contains("validation loss"), "{log}");
    let m: Value =
        serde_json::from_str(&std::fs::read_to_string(models.join("bc-perturb-smoke-seed0.json")).unwrap()).unwrap();
    assert_eq!(m["weights_sha256"], manifest["checkpoints"]["bc-perturb"]["0"]["weights_sha256"]);

    // A run directory that ran other weights for a (planner, seed) refuses to mix them in.
    let mut old = manifest.clone();
    old["checkpoints"]["bc-perturb"]["0"]["weights_sha256"] = Value::from("0".repeat(64));
    std::fs::write(out.join("manifest.json"), serde_json::to_string(&old).unwrap()).unwrap();
    let refused = bench(
        &[
            "run",
            "--planners",
            "bc-perturb",
            "--profile",
            "smoke",
            "--models",
            models_s,
            "--seeds",
            "1",
            "--count",
            "2",
            "--out",
            out_s,
        ],
        dir.path(),
    );
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("bc-perturb seed 0 from another checkpoint"), "{stderr}");
}

#[test]
fn a_sweep_trains_and_runs_each_point_then_reports_it() {
    let dir = tempfile::tempdir().unwrap();
    let (models, out) = (dir.path().join("models"), dir.path().join("sweep"));
    let args = |extra: &[&'static str]| {
        let mut v: Vec<String> =
            ["sweep", "--planner", "sac-exkl", "--seeds", "2", "--count", "1", "--profile", "smoke"]
                .iter()
                .map(|s| s.to_string())
                .collect();
        v.extend(["--models".into(), models.to_str().unwrap().into(), "--out".into(), out.to_str().unwrap().into()]);
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let wrong = args(&["--w-kl", "0.3"]);
    let refused = bench(&wrong.iter().map(String::as_str).collect::<Vec<_>>(), dir.path());
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("sac-exkl sweeps --kl"));
    let good = args(&["--kl", "0,1"]);
    ok(&good.iter().map(String::as_str).collect::<Vec<_>>(), dir.path());
    for kl in ["0", "1"] {
        for seed in 0..2 {
            assert!(models.join(format!("sac-exkl-smoke+kl={kl}-seed{seed}.safetensors")).exists());
        }
        let manifest = std::fs::read_to_string(models.join(format!("sac-exkl-smoke+kl={kl}-seed0.json"))).unwrap();
        let m: Value = serde_json::from_str(&manifest).unwrap();
        assert_eq!(m["config"]["rl"]["exkl_alpha"].as_f64(), Some(kl.parse().unwrap()));
        assert!(out.join(format!("points/kl={kl}/summary.json")).exists());
    }
    // Both points started from the same BC-perturb checkpoints (trained once, under the base name).
    assert!(models.join("bc-perturb-smoke-seed0.safetensors").exists());
    let index: Value = serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(index["points"].as_array().unwrap().len(), 2);
    assert_eq!(index["x"], "kl");
    let table = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert_eq!(table.lines().filter(|l| l.starts_with("| 0 |") || l.starts_with("| 1 |")).count(), 2, "{table}");
    assert!(out.join("plots/sweep.svg").exists() && out.join("plots/sweep.png").exists());
    // `bench report` on the sweep directory writes the sweep's report again.
    std::fs::remove_file(out.join("sweep.md")).unwrap();
    ok(&["report", out.to_str().unwrap()], dir.path());
    assert!(out.join("sweep.md").exists());
}

#[test]
fn a_planner_that_fails_every_scene_is_a_marked_row_and_a_nonzero_exit() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let args = ["run", "--planners", "idm,exec:true", "--seeds", "1", "--count", "5", "--out", out.to_str().unwrap()];
    let done = bench(&args, dir.path());
    assert_eq!(done.status.code(), Some(3), "{}", String::from_utf8_lossy(&done.stderr));
    assert!(String::from_utf8_lossy(&done.stderr).contains("5 scene(s) failed in the planner"));
    // The report was written all the same, with the failed planner marked and never bold.
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    // Three tables with the mark, then the interval tables (intervals, IQM) without.
    let rows: Vec<&str> =
        tables.lines().filter(|l| l.starts_with("| exec:true") && !l.contains(" [")).take(3).collect();
    assert_eq!(rows.len(), 3, "{tables}");
    assert!(rows.iter().all(|r| r.starts_with("| exec:true † |") && !r.contains("**")), "{rows:?}");
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let failed = &summary["planners"]["exec:true"];
    assert_eq!(failed["failed_scenes_unique"]["mean"], 5.0);
    assert_eq!(failed["failure"]["mean"], 5.0);
    assert!(failed["ade_m"]["mean"].is_null(), "{failed}");
    // Resumed, the same exit status and the same tables.
    let again = bench(&args, dir.path());
    assert_eq!(again.status.code(), Some(3));
    assert_eq!(std::fs::read_to_string(out.join("tables.md")).unwrap(), tables);
}

#[test]
fn bad_durations_and_seed_counts_are_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let base = ["run", "--planners", "idm", "--seeds", "1", "--count", "1", "--out", out.to_str().unwrap()];
    for budget in ["-1", "NaN", "inf", "1e30", "0"] {
        let flag = format!("--step-budget-s={budget}");
        let mut args = base.to_vec();
        args.push(&flag);
        let r = bench(&args, dir.path());
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "--step-budget-s {budget}: {err}");
        assert!(err.contains("--step-budget-s"), "{err}");
    }
    let r = Command::new(env!("CARGO_BIN_EXE_bench"))
        .args(["run", "--planners", "exec:true", "--seeds", "1", "--count", "1", "--out", out.to_str().unwrap()])
        .env("BENCH_CACHE_DIR", dir.path())
        .env("BENCH_EXEC_TIMEOUT_S", "inf")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(err.contains("BENCH_EXEC_TIMEOUT_S"), "{err}");
    let mut args = base.to_vec();
    args[4] = "0";
    let r = bench(&args, dir.path());
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--seeds 0"));
    assert!(!out.exists(), "no half-made run directory is left");
}

#[test]
fn export_refuses_to_replace_what_is_not_a_regular_file() {
    let dir = tempfile::tempdir().unwrap();
    let r = bench(&["scenes", "export", "--set", "heldout", "--count", "1", "--out", "/dev/full"], dir.path());
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(err.contains("/dev/full") && err.contains("not a regular file"), "{err}");
    assert!(std::fs::metadata("/dev/full").is_ok_and(|m| !m.is_file()), "the device is still there");
    assert!(!Path::new("/dev/full.tmp").exists());
}

#[test]
fn runs_on_a_relative_scene_path_report_from_anywhere_and_a_hung_planner_gets_the_step_budget() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let export = bench(
        &["scenes", "export", "--set", "heldout", "--count", "1", "--out", &d.join("s.mcap").display().to_string()],
        d,
    );
    assert!(export.status.success(), "{}", String::from_utf8_lossy(&export.stderr));
    // `--scenes s.mcap` relative to the working folder; the manifest keeps the absolute path.
    let started = std::time::Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_bench"))
        .current_dir(d)
        .env("BENCH_CACHE_DIR", d)
        .args(["run", "--planners", "idm,exec:sleep 60", "--seeds", "1", "--scenes", "s.mcap", "--out", "r"])
        .args(["--step-budget-s", "0.5"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        started.elapsed() < std::time::Duration::from_secs(25),
        "the hung planner was waited on for {:?}",
        started.elapsed()
    );
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(d.join("r/summary.json")).unwrap()).unwrap();
    let set = summary["manifest"]["scenes"]["set"].as_str().unwrap();
    assert_eq!(Path::new(set), d.join("s.mcap"), "absolute: {set}");
    assert!(summary["planner_failures"][0].as_str().unwrap().contains("no answer within 0.5 s"), "{summary}");
    // `bench replay` reads the scenes again, from another working folder.
    let elsewhere = tempfile::tempdir().unwrap();
    let replay = Command::new(env!("CARGO_BIN_EXE_bench"))
        .current_dir(elsewhere.path())
        .args(["replay", &d.join("r").display().to_string(), "--worst", "1"])
        .output()
        .unwrap();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stderr));
}

#[test]
fn score_refuses_poses_in_another_frame() {
    let dir = tempfile::tempdir().unwrap();
    let n = 248;
    let traj = serde_json::json!({ "x": vec![1e308; n], "y": vec![0.0; n], "yaw": vec![0.0; n] });
    let file = dir.path().join("t.json");
    std::fs::write(&file, traj.to_string()).unwrap();
    let r = bench(
        &["score", "--scenes", "heldout", "--scene", "0", "--trajectory", file.to_str().unwrap(), "--json"],
        dir.path(),
    );
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(err.contains("pose 0") && err.contains("world frame"), "{err}");
}

#[test]
fn a_failed_import_leaves_no_temporary_file() {
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("broken.tfrecord");
    std::fs::write(&broken, b"\x10\x00\x00\x00\x00\x00\x00\x00garbage that is no record").unwrap();
    let out = dir.path().join("out.mcap");
    let r = bench(
        &["scenes", "import", "--format", "waymo", "--input", broken.to_str().unwrap(), "--out", out.to_str().unwrap()],
        dir.path(),
    );
    assert_eq!(r.status.code(), Some(1), "{}", String::from_utf8_lossy(&r.stderr));
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name()).collect();
    assert!(!out.exists() && left.iter().all(|n| !n.to_string_lossy().ends_with(".tmp")), "{left:?}");
}

/// Ten seeds through training, running in shards, merging and the report.
#[test]
fn ten_seeds_train_run_in_shards_merge_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let path = |name: &str| d.join(name).to_str().unwrap().to_string();
    let models = path("models");
    for shard in ["0/2", "1/2"] {
        let out = path(&format!("shard-{}", &shard[..1]));
        ok(
            &[
                "run",
                "--planners",
                "idm,bc-perturb",
                "--profile",
                "smoke",
                "--models",
                &models,
                "--seeds",
                "10",
                "--count",
                "2",
                "--scene-block",
                "1",
                "--shard",
                shard,
                "--out",
                &out,
            ],
            d,
        );
    }
    for seed in 0..10 {
        assert!(d.join(format!("models/bc-perturb-smoke-seed{seed}.safetensors")).exists(), "seed {seed} trained");
    }
    ok(&["merge", &path("shard-0"), &path("shard-1"), "--out", &path("merged")], d);
    let merged = d.join("merged");
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(merged.join("summary.json")).unwrap()).unwrap();
    let per_seed = summary["planners"]["bc-perturb"]["ade_m"]["per_seed"].as_array().unwrap();
    assert_eq!(per_seed.len(), 10);
    assert!(summary["planners"]["bc-perturb"]["ade_m"]["t95"].is_array());
    assert_eq!(summary["manifest"]["run_once"]["idm"]["skipped_seeds"], serde_json::json!([1, 2, 3, 4, 5, 6, 7, 8, 9]));
    assert!(merged.join("units/bc-perturb-seed9.scenes.parquet").exists());
    let compare = std::fs::read_to_string(merged.join("compare.md")).unwrap();
    assert!(compare.contains("2 scenes and 10 seeds") && compare.contains("| idm |"), "{compare}");
    assert!(std::fs::read_to_string(merged.join("claims.md")).unwrap().contains("(2 scenes, 10 seeds)"));
}
