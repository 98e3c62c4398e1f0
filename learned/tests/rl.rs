//! The RL planners under the `smoke` profile end to end: each of PPO, SAC, SAC-ExKL and SAC-ImKL
//! trains from a BC-perturb checkpoint, saves, loads and drives held-out scenes; the reference
//! policy π0 is BC-perturb's executed step through the harness's inverse dynamics; training is
//! deterministic for a seed.

use harness::kinematics::{inverse_dynamics, EgoPose, KinematicLimits, LocalPose};
use harness::runner::{simulate, SimConfig};
use harness::{EgoView, Plan, Planner};
use learned::checkpoint::{self, TrainingData};
use learned::jobs;
use learned::rl::env::to_normalised;
use learned::rl::nets::{Actor, PRIOR_ACTION_BOUND};
use learned::rl::RlPolicy;
use learned::tch::{nn, Device, Tensor};
use learned::{LearnedPlanner, Method, Profile};
use scenarios::generated::Split;
use scenarios::Scene;

fn smoke() -> (Profile, TrainingData) {
    let profile = Profile::named("smoke").unwrap();
    let data = checkpoint::training_data(&profile, None).unwrap();
    (profile, data)
}

fn logged(s: &Scene, upto: usize) -> Vec<EgoPose> {
    s.frames[..=upto].iter().map(|f| EgoPose::from(&f.ego)).collect()
}

#[test]
fn each_rl_planner_trains_from_bc_perturb_saves_and_drives_heldout_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let (profile, data) = smoke();
    // Without BC-perturb there is nothing to start from, and the error says so.
    let err =
        jobs::train_and_save(Method::Sac, &profile, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap_err().to_string();
    assert!(err.contains("starts from bc-perturb seed 0"), "{err}");
    jobs::train_and_save(Method::BcPerturb, &profile, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap();
    let scenes = scenarios::set::generate_range(Split::Heldout, 0, 2).unwrap();
    let indexed: Vec<(usize, &Scene)> = scenes.iter().enumerate().collect();
    for method in [Method::Ppo, Method::Sac, Method::SacExkl, Method::SacImkl] {
        let mut steps_seen = 0;
        let m = jobs::train_and_save(method, &profile, 0, &data, dir.path(), Device::Cpu, |e| {
            if let learned::validation::TrainEvent::Step { done, loss } = e {
                assert!(loss.is_finite());
                steps_seen = done;
            }
        })
        .unwrap();
        let name = method.name();
        let steps = profile.settings(method).steps;
        assert!(steps_seen >= steps.min(300) / 2, "{name}: {steps_seen} steps reported");
        assert_eq!(m.curve.first().unwrap().step, 0);
        assert!(m.curve.last().unwrap().step >= steps, "{name}: {:?}", m.curve.last());
        for p in &m.curve {
            let c = p.closed_loop.as_ref().expect("RL curve points are closed-loop validations");
            assert_eq!(c.scenes, profile.rl.eval_scenes);
            assert!(c.mean_return.is_finite() && c.mean_return < 0.0 && c.d2r_mean_m >= 0.0, "{name}: {c:?}");
            assert_eq!(p.val_loss, -c.mean_return);
        }
        // The saved actor is that of the first point with the fewest failures.
        let kept = m.kept_step.expect("the kept point is recorded");
        let at = m.curve.iter().position(|p| p.step == kept).expect("the kept step is a curve point");
        let best = m.curve[at].closed_loop.as_ref().unwrap();
        for (i, p) in m.curve.iter().enumerate() {
            let c = p.closed_loop.as_ref().unwrap();
            assert!(!learned::validation::better_closed_loop(c, best), "{name}: step {} beats the kept {kept}", p.step);
            assert!(i >= at || c != best, "{name}: an earlier point ties the kept one");
        }
        let bc = checkpoint::read_manifest(dir.path(), "bc-perturb", "smoke", 0).unwrap().unwrap();
        assert_eq!(m.initialised_from.as_deref(), Some(bc.weights_sha256.as_str()));
        assert_eq!(checkpoint::status(dir.path(), method, &profile, 0), Ok(()));
        assert!(checkpoint::status(dir.path(), method, &profile, 1).is_err());

        let mut planner = LearnedPlanner::new(method, dir.path().into(), "smoke".into(), Device::Cpu);
        let runs = simulate(&mut planner, &indexed, 0, &SimConfig::default(), |_| {});
        for (r, s) in runs.iter().zip(&scenes) {
            assert_eq!(r.error, None, "{name}");
            assert_eq!(r.poses.len(), s.frames.len(), "{name}");
        }
        planner.reset(&[], 0).unwrap();
        let history = logged(&scenes[0], 5);
        match &planner.plan(&[EgoView::new(&scenes[0], 0, 5, &history)]).unwrap()[0] {
            Plan::Action(a) => {
                let l = KinematicLimits::DEFAULT;
                assert!(a.yaw_rate_radps.abs() <= l.max_yaw_rate_radps && a.accel_mps2.abs() <= l.max_accel_mps2);
            }
            p => panic!("{name}: an RL planner plans controls, got {p:?}"),
        }
    }
    // A BC-perturb trained again makes every planner that started from it stale.
    let mut longer = profile.clone();
    longer.bc.steps += 1;
    jobs::train_and_save(Method::BcPerturb, &longer, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap();
    let why = checkpoint::status(dir.path(), Method::SacImkl, &profile, 0).unwrap_err().to_string();
    assert!(why.contains("bc-perturb checkpoint it started from"), "{why}");
}

#[test]
fn the_untrained_residual_actor_is_pi0_bc_perturbs_step_through_the_inverse_dynamics() {
    let dir = tempfile::tempdir().unwrap();
    let (profile, data) = smoke();
    assert!(profile.rl.residual_actor);
    jobs::train_and_save(Method::BcPerturb, &profile, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap();
    let bc = checkpoint::load(dir.path(), "bc-perturb", "smoke", 0, Device::Cpu).unwrap();
    let mut tensors: Vec<(String, Tensor)> =
        bc.vs.variables().into_iter().map(|(k, v)| (format!("backbone.{k}"), v)).collect();
    let fresh = nn::VarStore::new(Device::Cpu);
    let _actor = Actor::new(&(fresh.root() / "actor"), 33, profile.rl.hidden, true, profile.rl.log_std0);
    tensors.extend(fresh.variables());
    let mut policy = RlPolicy::from_tensors("pi0", &tensors, &profile, Device::Cpu).unwrap();
    let mut bc_planner = LearnedPlanner::new(Method::BcPerturb, dir.path().into(), "smoke".into(), Device::Cpu);
    bc_planner.reset(&[], 0).unwrap();
    let s = &scenarios::set::generate_range(Split::Heldout, 0, 1).unwrap()[0];
    let limits = KinematicLimits::DEFAULT;
    for t in [3, 40, 120] {
        let history = logged(s, t);
        let views = [EgoView::new(s, 0, t, &history)];
        let Plan::Trajectory(poses) = &bc_planner.plan(&views).unwrap()[0] else { panic!("BC plans poses") };
        let first: LocalPose = poses[0];
        let want = to_normalised(inverse_dynamics(first, history[t].speed_mps, s.dt_s), &limits)
            .map(|a| a.clamp(-PRIOR_ACTION_BOUND, PRIOR_ACTION_BOUND));
        let Plan::Action(got) = policy.plan(&views).unwrap()[0] else { panic!("RL plans controls") };
        let got = to_normalised(got, &limits);
        for k in 0..2 {
            assert!(
                (got[k] - want[k]).abs() < 1e-4,
                "frame {t}: π0 {got:?}, BC-perturb through the inverse dynamics {want:?}"
            );
        }
    }
}

#[test]
fn training_an_rl_planner_twice_gives_the_same_weights() {
    let (profile, data) = smoke();
    let sha = |dir: &std::path::Path| {
        jobs::train_and_save(Method::BcPerturb, &profile, 1, &data, dir, Device::Cpu, |_| {}).unwrap();
        jobs::train_and_save(Method::SacExkl, &profile, 1, &data, dir, Device::Cpu, |_| {}).unwrap().weights_sha256
    };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    assert_eq!(sha(a.path()), sha(b.path()));
}
