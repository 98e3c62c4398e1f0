//! Reactive agents (`--agents reactive`) end to end on generated scenes: what planners see, what
//! the metrics measure, determinism, and the run directory's record of the choice.

mod common;
use common::one_seed_spec as spec;
use harness::agents::{AgentMode, ReactiveIdm, SimulatedAgents};
use harness::experiment::{run, RunError};
use harness::kinematics::{Action, EgoPose};
use harness::metrics::score_in;
use harness::runner::{simulate, SceneRun, SimConfig};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use scenarios::generated::{generate, Split};
use scenarios::{AgentState, Scene};

fn scenes(n: u64) -> Vec<Scene> {
    (0..n).map(|i| generate(Split::Heldout, i).unwrap()).collect()
}

const REACTIVE: SimConfig = SimConfig {
    limits: harness::kinematics::KinematicLimits::DEFAULT,
    step_budget: std::time::Duration::from_secs(10),
    route: true,
    agents: AgentMode::Reactive,
};

/// Follows the log, or brakes to a stop after 3 s; records the agents it is shown in slot 0.
struct Watcher {
    brake: bool,
    seen: Vec<Vec<AgentState>>,
}

impl Planner for Watcher {
    fn name(&self) -> &str {
        if self.brake {
            "brake"
        } else {
            "replay"
        }
    }
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        self.seen.clear();
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        if let Some(v) = views.iter().find(|v| v.slot() == 0) {
            self.seen.push(v.agents().to_vec());
            assert_eq!(v.agents_at(v.frame_index()).unwrap(), v.agents());
            let c = v.agent_columns_at(v.frame_index()).unwrap();
            assert!(v.agents().iter().enumerate().all(|(r, a)| c.x[r] == a.centroid.x && c.y[r] == a.centroid.y));
        }
        Ok(views
            .iter()
            .map(|v| match (self.brake, v.frame_index() >= 30) {
                (true, true) => Plan::Action(Action { yaw_rate_radps: 0.0, accel_mps2: -6.0 }),
                _ => Plan::FollowLog,
            })
            .collect())
    }
}

fn drive(brake: bool, s: &[Scene], config: &SimConfig) -> (Vec<SceneRun>, Vec<Vec<AgentState>>) {
    let indexed: Vec<(usize, &Scene)> = s.iter().enumerate().collect();
    let mut p = Watcher { brake, seen: vec![] };
    let runs = simulate(&mut p, &indexed, 0, config, |_| {});
    (runs, p.seen)
}

#[test]
fn log_replay_among_reactive_agents_stays_on_the_log_and_collides_with_nothing() {
    let s = scenes(6);
    let (runs, _) = drive(false, &s, &REACTIVE);
    for r in &runs {
        assert_eq!(r.metrics.failure(), 0, "{}", r.scene_id);
        assert!(r.metrics.agents_log_deviation_m < 1.0, "{}: {}", r.scene_id, r.metrics.agents_log_deviation_m);
    }
    let mean = runs.iter().map(|r| r.metrics.agents_log_deviation_m).sum::<f64>() / runs.len() as f64;
    assert!(mean < 0.5, "agents stay within 0.5 m of their logs on average ({mean:.3} m)");
}

#[test]
fn followers_stop_behind_a_braking_ego_instead_of_running_into_it() {
    let s = scenes(12);
    let (logged, _) = drive(true, &s, &SimConfig::default());
    let (reactive, seen) = drive(true, &s, &REACTIVE);
    let rear = |runs: &[SceneRun]| runs.iter().filter(|r| r.metrics.cr_fail()).count();
    assert!(rear(&logged) >= 4, "log-replayed followers run into a stopped ego ({} scenes)", rear(&logged));
    assert!(rear(&reactive) * 2 <= rear(&logged), "reactive {} against log {}", rear(&reactive), rear(&logged));
    // A stopped ego is never at fault, whatever hits it.
    let mut stopped_hits = 0;
    for r in logged.iter().chain(&reactive) {
        for f in r.frames.iter().filter(|f| f.collision.is_some() && f.speed_mps <= 0.05) {
            assert_eq!(f.collision_class, Some(harness::collision::CollisionClass::StoppedEgo));
            assert!(!f.at_fault, "{} frame {}", r.scene_id, f.frame);
            stopped_hits += 1;
        }
        assert!(r.metrics.at_fault_frames <= r.metrics.cl_frames());
    }
    assert!(stopped_hits > 0, "the stopped ego was hit");
    // The agents the planner was shown are the simulated ones, which left their log.
    let ego: Vec<EgoPose> = reactive[0].poses.clone();
    let rebuilt = SimulatedAgents::replay(&s[0], &ego, ReactiveIdm::DEFAULT);
    assert_eq!(seen.len(), s[0].frames.len() - 1);
    for (t, rows) in seen.iter().enumerate() {
        assert_eq!(rows.as_slice(), rebuilt.frame(t), "frame {t}");
    }
    assert!(reactive.iter().any(|r| r.metrics.agents_log_deviation_m > 1.0), "someone waited behind the ego");
    // The metrics are a function of the scene and the ego poses: scoring them again, the agents
    // rebuilt, gives the run's numbers.
    for (r, scene) in reactive.iter().zip(&s) {
        let (frames, metrics) = score_in(scene, AgentMode::Reactive, &r.poses);
        assert_eq!(metrics, r.metrics, "{}", r.scene_id);
        assert_eq!(frames, r.frames);
    }
}

#[test]
fn reactive_runs_do_not_depend_on_the_thread_count() {
    let s = scenes(5);
    let at = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| drive(true, &s, &REACTIVE).0)
    };
    let (one, two) = (at(1), at(2));
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(a.poses, b.poses);
        assert_eq!(a.frames, b.frames);
        assert_eq!(a.metrics, b.metrics);
    }
}

#[test]
fn a_run_directory_holds_runs_with_one_kind_of_agents() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenes(2);
    let names = vec!["replay".to_string()];
    let make =
        |_: &str| -> Result<Box<dyn Planner>, PlannerError> { Ok(Box::new(Watcher { brake: false, seen: vec![] })) };
    let logged = spec(dir.path(), &s, &names);
    run(&logged, &make, |_, _, _| {}, |_| {}).unwrap().unwrap();
    let manifest = harness::experiment::read_manifest(dir.path()).unwrap();
    assert_eq!(manifest.simulator.agents, harness::agents::AgentMode::Log);
    let reactive = harness::experiment::RunSpec { config: REACTIVE, ..spec(dir.path(), &s, &names) };
    match run(&reactive, &make, |_, _, _| {}, |_| {}) {
        Err(RunError::Mismatch { what, .. }) => assert!(what.contains("simulator"), "{what}"),
        other => panic!("a reactive run into a log-replay directory must be refused, got {other:?}"),
    }
}
