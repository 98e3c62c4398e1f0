//! The simulator end to end on generated scenes, with test planners.

use harness::experiment::{run, RunSpec, UnitStatus};
use harness::kinematics::{Action, LocalPose};
use harness::results::{block_files, read_scenes, rows_of, unit_files, write_block, write_unit};
use harness::runner::{simulate, SimConfig};
use harness::shard::{Block, DEFAULT_SCENE_BLOCK};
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
    let spec = RunSpec {
        dir: dir.path(),
        set_name: "test".into(),
        set_hash: "h".into(),
        scenes: &s,
        planners: &names,
        seeds: &[6, 7],
        config: SimConfig::default(),
        command: vec![],
        scene_block: DEFAULT_SCENE_BLOCK,
        shard: None,
        checkpoints: serde_json::Value::Null,
    };
    // A finished work unit found in the directory is resumed, not run again.
    write_block(dir.path(), "coast", 7, Block { first: 0, end: 3 }, &runs).unwrap();
    let mut statuses = Vec::new();
    let summary = run(&spec, &make, |_, seed, st| statuses.push((seed, st.clone())), |_| {}).unwrap().unwrap();
    assert_eq!(statuses, vec![(6, UnitStatus::Ran), (7, UnitStatus::Resumed)]);
    let again = run(&spec, &make, |_, _, st| assert_eq!(*st, UnitStatus::Resumed), |_| {}).unwrap().unwrap();
    assert_eq!(summary["planners"], again["planners"]);
    assert_eq!(summary["planners"]["coast"]["ade_m"]["per_seed"].as_array().unwrap().len(), 2);
    // A damaged unit file is not trusted: that unit runs again.
    let (seed6, _) = block_files(dir.path(), "coast", 6, Block { first: 0, end: 3 });
    std::fs::write(&seed6, b"not parquet").unwrap();
    let mut statuses = Vec::new();
    let third = run(&spec, &make, |_, seed, st| statuses.push((seed, st.clone())), |_| {}).unwrap().unwrap();
    assert_eq!(statuses, vec![(6, UnitStatus::Ran), (7, UnitStatus::Resumed)]);
    assert_eq!(third["planners"], summary["planners"]);
    // Another scene set in the same directory is refused.
    let other = RunSpec { set_hash: "other".into(), ..spec };
    assert!(run(&other, &make, |_, _, _| {}, |_| {}).unwrap_err().to_string().contains("another --out"));
}
