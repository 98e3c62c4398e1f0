//! The simulator end to end on generated scenes, with test planners.

mod common;
use common::one_seed_spec as spec;
use harness::experiment::{run, RunSpec, UnitStatus};
use harness::kinematics::{Action, LocalPose};
use harness::results::{block_files, read_scenes, rows_of, unit_files, write_block, write_unit};
use harness::runner::{simulate, SimConfig};
use harness::shard::Block;
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use scenarios::generated::{generate, Split};
use scenarios::Scene;

/// Plays back whatever it is told, so the simulator's handling of each plan can be checked.
struct Scripted {
    name: &'static str,
    plan: fn(&EgoView<'_>) -> Plan,
}

impl Planner for Scripted {
    fn name(&self) -> &str {
        self.name
    }
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Ok(views.iter().map(|v| (self.plan)(v)).collect())
    }
}

fn scenes(n: u64) -> Vec<Scene> {
    (0..n).map(|i| generate(Split::Heldout, i).unwrap()).collect()
}

#[test]
fn following_the_log_scores_perfectly_and_standing_still_does_not() {
    let s = scenes(4);
    let indexed: Vec<(usize, &Scene)> = s.iter().enumerate().collect();
    let mut replay = Scripted { name: "replay", plan: |_| Plan::FollowLog };
    for r in simulate(&mut replay, &indexed, 0, &SimConfig::default(), |_| {}) {
        assert_eq!(r.poses.len(), 248);
        assert_eq!(r.metrics.ade_m, 0.0);
        assert_eq!(r.metrics.failure(), 0, "{}", r.scene_id);
        assert!(r.error.is_none());
    }
    let mut stop = Scripted { name: "brake", plan: |_| Plan::Action(Action { yaw_rate_radps: 0.0, accel_mps2: -6.0 }) };
    let runs = simulate(&mut stop, &indexed, 0, &SimConfig::default(), |_| {});
    assert!(runs.iter().all(|r| r.metrics.ade_m > 1.0));
    assert!(runs.iter().any(|r| r.metrics.passive));
}

#[test]
fn trajectories_go_through_the_inverse_dynamics() {
    let s = scenes(2);
    let indexed: Vec<(usize, &Scene)> = s.iter().enumerate().collect();
    // One metre ahead every step is 10 m/s straight on.
    let mut p =
        Scripted { name: "ahead", plan: |_| Plan::Trajectory(vec![LocalPose { x: 1.0, y: 0.0, yaw_rad: 0.0 }]) };
    let runs = simulate(&mut p, &indexed, 0, &SimConfig::default(), |_| {});
    for r in &runs {
        let last = r.poses.last().unwrap();
        assert!((last.yaw_rad - r.poses[0].yaw_rad).abs() < 1e-9);
        // The speed reaches 10 m/s within the 6 m/s² limit and then holds.
        assert!((last.speed_mps - 10.0).abs() < 1e-9, "speed {}", last.speed_mps);
    }
}

#[test]
fn bad_plans_fail_their_scenes_and_the_run_goes_on() {
    let s = scenes(3);
    let indexed: Vec<(usize, &Scene)> = s.iter().enumerate().collect();
    let mut nan = Scripted {
        name: "nan",
        plan: |v| {
            if v.slot() == 1 && v.frame_index() == 5 {
                Plan::Action(Action { yaw_rate_radps: f64::NAN, accel_mps2: 0.0 })
            } else {
                Plan::FollowLog
            }
        },
    };
    let runs = simulate(&mut nan, &indexed, 0, &SimConfig::default(), |_| {});
    assert!(runs[0].error.is_none() && runs[2].error.is_none());
    let e = runs[1].error.as_deref().unwrap();
    assert!(e.contains("frame 5") && e.contains("non-finite"), "{e}");
    assert_eq!(runs[1].poses.len(), 6);
    assert_eq!(runs[2].poses.len(), 248);

    let mut panics = Scripted {
        name: "panics",
        plan: |v| {
            if v.frame_index() == 3 {
                panic!("model exploded");
            }
            Plan::FollowLog
        },
    };
    let runs = simulate(&mut panics, &indexed, 0, &SimConfig::default(), |_| {});
    assert!(runs.iter().all(|r| r
        .error
        .as_deref()
        .is_some_and(|e| e.contains("panicked at frame 3") && e.contains("model exploded"))));

    let mut slow = Scripted {
        name: "slow",
        plan: |_| {
            std::thread::sleep(std::time::Duration::from_millis(5));
            Plan::FollowLog
        },
    };
    let config = SimConfig { step_budget: std::time::Duration::from_millis(1), ..SimConfig::default() };
    let runs = simulate(&mut slow, &indexed, 0, &config, |_| {});
    assert!(runs.iter().all(|r| r.error.as_deref().is_some_and(|e| e.contains("step budget"))));
}

#[test]
fn unit_files_round_trip_and_runs_resume() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenes(3);
    let indexed: Vec<(usize, &Scene)> = s.iter().enumerate().collect();
    let mut p = Scripted { name: "coast", plan: |_| Plan::Action(Action { yaw_rate_radps: 0.02, accel_mps2: 0.0 }) };
    let runs = simulate(&mut p, &indexed, 7, &SimConfig::default(), |_| {});
    write_unit(dir.path(), "coast", 7, &runs).unwrap();
    let (scenes_file, frames_file) = unit_files(dir.path(), "coast", 7);
    assert!(frames_file.exists());
    assert_eq!(read_scenes(&scenes_file).unwrap(), rows_of(&runs));

    let names = vec!["coast".to_string()];
    let make = |_: &str| -> Result<Box<dyn Planner>, PlannerError> {
        Ok(Box::new(Scripted {
            name: "coast",
            plan: |_| Plan::Action(Action { yaw_rate_radps: 0.02, accel_mps2: 0.0 }),
        }))
    };
    let spec = RunSpec::new(dir.path(), "test", &s, &names, &[6, 7]);
    // A finished work unit found in the directory is resumed, not run again.
    let seed7 = RunSpec {
        seeds: &[7],
        set_name: spec.set_name.clone(),
        set_hash: spec.set_hash.clone(),
        command: vec![],
        checkpoints: None,
        ..spec
    };
    run(&seed7, &make, |_, _, _| {}, |_| {}).unwrap().unwrap();
    let (block7, _) = block_files(dir.path(), "coast", 7, Block { first: 0, end: 3 });
    assert_eq!(read_scenes(&block7).unwrap(), rows_of(&runs), "the same rows as simulated above");
    // A block file the run did not write (no checksum of it in the manifest) is not trusted.
    write_block(dir.path(), "coast", 6, Block { first: 0, end: 3 }, &runs).unwrap();
    let mut statuses = Vec::new();
    let summary = json(run(&spec, &make, |_, seed, st| statuses.push((seed, st.clone())), |_| {}).unwrap().unwrap());
    assert_eq!(statuses, vec![(6, UnitStatus::Ran), (7, UnitStatus::Resumed)]);
    let again = json(run(&spec, &make, |_, _, st| assert_eq!(*st, UnitStatus::Resumed), |_| {}).unwrap().unwrap());
    assert_eq!(summary["planners"], again["planners"]);
    assert_eq!(summary["planners"]["coast"]["ade_m"]["per_seed"].as_array().unwrap().len(), 2);
    // A damaged unit file is not trusted: that unit runs again.
    let (seed6, _) = block_files(dir.path(), "coast", 6, Block { first: 0, end: 3 });
    std::fs::write(&seed6, b"not parquet").unwrap();
    let mut statuses = Vec::new();
    let third = json(run(&spec, &make, |_, seed, st| statuses.push((seed, st.clone())), |_| {}).unwrap().unwrap());
    assert_eq!(statuses, vec![(6, UnitStatus::Ran), (7, UnitStatus::Resumed)]);
    assert_eq!(third["planners"], summary["planners"]);
    // Another scene set in the same directory is refused.
    let other = RunSpec { set_hash: "other".into(), ..spec };
    assert!(run(&other, &make, |_, _, _| {}, |_| {}).unwrap_err().to_string().contains("another --out"));
}

/// Fails every scene at `frame` (a planner that breaks part way through).
struct FailsAt {
    name: String,
    frame: usize,
}

impl Planner for FailsAt {
    fn name(&self) -> &str {
        &self.name
    }
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        if views[0].frame_index() >= self.frame {
            return Err(PlannerError::Failed { name: self.name.clone(), reason: "broken on purpose".into() });
        }
        Ok(views.iter().map(|_| Plan::FollowLog).collect())
    }
}

#[test]
fn scenes_a_planner_failed_on_are_failures_and_never_zero_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenes(3);
    // "broken" fails at frame 0 (no frame of its own), "late" at frame 4 (frames that are all on
    // the log): before, both scored ADE 0 and Failure 0, better than any planner that drives.
    let names = vec!["broken".to_string(), "late".to_string(), "replay".to_string()];
    let make = |n: &str| -> Result<Box<dyn Planner>, PlannerError> {
        Ok(match n {
            "broken" => Box::new(FailsAt { name: n.into(), frame: 0 }),
            "late" => Box::new(FailsAt { name: n.into(), frame: 4 }),
            _ => Box::new(Scripted { name: "replay", plan: |_| Plan::FollowLog }),
        })
    };
    let summary = json(run(&spec(dir.path(), &s, &names), &make, |_, _, _| {}, |_| {}).unwrap().unwrap());
    let get = |p: &str, k: &str| summary["planners"][p][k]["mean"].clone();
    for p in ["broken", "late"] {
        assert_eq!(get(p, "failure"), 3.0, "{p}: each errored scene is one failure");
        assert_eq!(get(p, "failed_scenes_unique"), 3.0);
        assert_eq!(get(p, "planner_errors"), 3.0);
        assert_eq!(get(p, "scenes_scored"), 0.0);
        for k in ["ade_m", "d2r_mean_m", "cl_frames", "acc_abs_mean_mps2", "acc_over_2_pct"] {
            assert!(get(p, k).is_null(), "{p} {k} is missing, not {}", get(p, k));
        }
    }
    assert_eq!(get("replay", "failure"), 0.0);
    assert_eq!(get("replay", "scenes_scored"), 3.0);
    assert_eq!(get("replay", "ade_m"), 0.0);
}

#[test]
fn planners_whose_names_differ_only_in_punctuation_keep_their_own_files() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenes(2);
    // Both names mapped to `exec_p_crash_mid` before, so the second reused the first's results.
    let names = vec!["exec:p crash mid".to_string(), "exec:p crash_mid".to_string()];
    let make = |n: &str| -> Result<Box<dyn Planner>, PlannerError> {
        Ok(if n.ends_with(" mid") {
            Box::new(FailsAt { name: n.into(), frame: 2 })
        } else {
            Box::new(Scripted { name: "replay", plan: |_| Plan::FollowLog })
        })
    };
    let summary = json(run(&spec(dir.path(), &s, &names), &make, |_, _, _| {}, |_| {}).unwrap().unwrap());
    assert_eq!(summary["planners"][&names[0]]["planner_errors"]["mean"], 2.0);
    assert_eq!(summary["planners"][&names[1]]["planner_errors"]["mean"], 0.0);
    assert_ne!(unit_files(dir.path(), &names[0], 0).0, unit_files(dir.path(), &names[1], 0).0);
    let files = &summary["manifest"]["planner_files"];
    assert_ne!(files[&names[0]], files[&names[1]]);
    assert_eq!(harness::results::file_key("bc-perturb"), "bc-perturb", "plain names keep their files");
    // A very long command still gives a file name well inside the usual 255-byte limit.
    let long = format!("exec:{}", "x ".repeat(500));
    assert!(harness::results::file_key(&long).len() < 80);
}

#[test]
fn a_run_directory_in_use_is_refused_and_a_dead_holder_is_taken_over() {
    use harness::experiment::{RunLock, LOCK_FILE};
    let dir = tempfile::tempdir().unwrap();
    let s = scenes(1);
    let names = vec!["replay".to_string()];
    let make = |_: &str| -> Result<Box<dyn Planner>, PlannerError> {
        Ok(Box::new(Scripted { name: "replay", plan: |_| Plan::FollowLog }))
    };
    // Another holder of the lock (as another process would hold it): the run is refused and
    // nothing is written.
    let lock_path = dir.path().join(LOCK_FILE);
    std::fs::write(&lock_path, "4242\n").unwrap();
    let other = std::fs::OpenOptions::new().read(true).write(true).open(&lock_path).unwrap();
    other.lock().unwrap();
    let err = run(&spec(dir.path(), &s, &names), &make, |_, _, _| {}, |_| {}).unwrap_err().to_string();
    assert!(err.contains("another bench process (pid 4242)"), "{err}");
    assert!(!dir.path().join("manifest.json").exists());
    // The holder ends (its lock goes with it); the file it left is taken over.
    drop(other);
    run(&spec(dir.path(), &s, &names), &make, |_, _, _| {}, |_| {}).unwrap().unwrap();
    assert_eq!(std::fs::read_to_string(&lock_path).unwrap().trim(), std::process::id().to_string());
    // Within one process the hold is shared, and released with its last holder.
    let outer = RunLock::acquire(dir.path()).unwrap();
    run(&spec(dir.path(), &s, &names), &make, |_, _, _| {}, |_| {}).unwrap().unwrap();
    let probe = std::fs::File::open(&lock_path).unwrap();
    assert!(probe.try_lock().is_err(), "held while `outer` lives");
    drop(outer);
    assert!(probe.try_lock().is_ok(), "released with the last holder");
}

/// Drives at a speed set by `accel(seed)`, and says whether it is deterministic.
struct SeededCruise {
    name: String,
    declares: bool,
    accel: fn(u64) -> f64,
    seed: u64,
}

impl Planner for SeededCruise {
    fn name(&self) -> &str {
        &self.name
    }
    fn reset(&mut self, _: &[SceneInfo], seed: u64) -> Result<(), PlannerError> {
        self.seed = seed;
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        let accel_mps2 = (self.accel)(self.seed);
        Ok(views.iter().map(|_| Plan::Action(Action { yaw_rate_radps: 0.0, accel_mps2 })).collect())
    }
    fn deterministic(&self) -> bool {
        self.declares
    }
}

#[test]
fn a_deterministic_planner_runs_at_its_first_seed_only_and_reports_as_every_seed() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenes(4);
    // The same planner twice: once declared deterministic, once not (so run at every seed).
    let names = vec!["once".to_string(), "every".to_string()];
    let make = |n: &str| -> Result<Box<dyn Planner>, PlannerError> {
        Ok(Box::new(SeededCruise { name: n.into(), declares: n == "once", accel: |_| 0.3, seed: 0 }))
    };
    let full = RunSpec { seeds: &[0, 1, 2], scene_block: 2, ..spec(dir.path(), &s, &names) };
    assert_eq!(harness::experiment::planned_units(&full, &["once".to_string()]).len(), 2 + 6);
    let mut units = Vec::new();
    let summary = json(run(&full, &make, |p, seed, _| units.push((p.to_string(), seed)), |_| {}).unwrap().unwrap());
    assert!(units.iter().filter(|u| u.0 == "once").all(|u| u.1 == 0), "{units:?}");
    let once = &summary["manifest"]["run_once"];
    assert_eq!(once["once"], serde_json::json!({ "ran_seed": 0, "skipped_seeds": [1, 2], "checked_seed": 1 }));
    assert!(once["every"].is_null());
    for seed in [1, 2] {
        assert!(!unit_files(dir.path(), "once", seed).0.exists(), "seed {seed} was skipped");
        assert!(unit_files(dir.path(), "every", seed).0.exists());
    }
    // Its skipped seeds read as the seed it ran: the same numbers as the planner run at every seed.
    assert_eq!(summary["planners"]["once"], summary["planners"]["every"]);
    assert_eq!(summary["deterministic_planners"], serde_json::json!(["once", "every"]));
    let finished = harness::experiment::read_units(dir.path()).unwrap();
    assert_eq!(finished.rows("once", 2), finished.rows("every", 2));
    // Resumed, nothing runs again and the check is kept.
    let again = json(run(&full, &make, |_, _, st| assert_eq!(*st, UnitStatus::Resumed), |_| {}).unwrap().unwrap());
    assert_eq!(again["manifest"]["run_once"], summary["manifest"]["run_once"]);
    // Shards of the same run merge into the same results.
    let (a, b, merged) = (dir.path().join("a"), dir.path().join("b"), dir.path().join("m"));
    for (i, d) in [&a, &b].iter().enumerate() {
        let shard = Some(harness::shard::Shard { index: i, count: 2 });
        run(&RunSpec { shard, seeds: &[0, 1, 2], scene_block: 2, ..spec(d, &s, &names) }, &make, |_, _, _| {}, |_| {})
            .unwrap();
    }
    let m = json(harness::experiment::merge(&[a, b], &merged, vec![]).unwrap());
    assert_eq!(m["planners"], summary["planners"]);
    assert_eq!(m["manifest"]["run_once"]["once"]["skipped_seeds"], serde_json::json!([1, 2]));
}

#[test]
fn a_planner_that_says_it_is_deterministic_and_is_not_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenes(3);
    let names = vec!["liar".to_string()];
    let make = |n: &str| -> Result<Box<dyn Planner>, PlannerError> {
        Ok(Box::new(SeededCruise { name: n.into(), declares: true, accel: |seed| 0.2 * seed as f64, seed: 0 }))
    };
    let two = RunSpec { seeds: &[0, 1], ..spec(dir.path(), &s, &names) };
    let err = run(&two, &make, |_, _, _| {}, |_| {}).unwrap_err();
    assert!(matches!(err, harness::experiment::RunError::NotDeterministic { first: 0, seed: 1, .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("`liar`") && text.contains(&s[0].id), "{text}");
    assert!(!block_files(dir.path(), "liar", 0, Block { first: 0, end: 3 }).0.exists(), "nothing written");
    // With one seed there is nothing to check, and nothing is skipped.
    let one = run(&RunSpec { seeds: &[0], ..two }, &make, |_, _, _| {}, |_| {}).unwrap().unwrap();
    assert!(one.manifest.run_once.is_empty());
}

/// A summary as `summary.json` holds it.
fn json(summary: harness::manifest::RunSummary) -> serde_json::Value {
    serde_json::to_value(summary).expect("a summary serialises")
}
