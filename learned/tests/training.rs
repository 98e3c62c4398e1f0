//! The `smoke` profile end to end: train, check the loss falls, save, load, plan in closed loop,
//! export to TorchScript and plan the same; and the ways a checkpoint is refused.

use std::path::Path;

use harness::kinematics::{EgoPose, LocalPose};
use harness::runner::{simulate, SceneRun, SimConfig};
use harness::{EgoView, Plan, Planner};
use learned::checkpoint::{self, TrainingData};
use learned::jobs;
use learned::tch::{CModule, Device, Kind, Tensor};
use learned::{LearnedPlanner, Method, Profile, TorchScriptPlanner};
use scenarios::generated::Split;
use scenarios::Scene;

fn smoke() -> (Profile, TrainingData) {
    let profile = Profile::named("smoke").unwrap();
    let data = checkpoint::training_data(&profile, None).unwrap();
    (profile, data)
}

fn heldout(n: usize) -> Vec<Scene> {
    scenarios::set::generate_range(Split::Heldout, 0, n).unwrap()
}

fn closed_loop(planner: &mut dyn Planner, scenes: &[Scene]) -> Vec<SceneRun> {
    let indexed: Vec<(usize, &Scene)> = scenes.iter().enumerate().collect();
    simulate(planner, &indexed, 0, &SimConfig::default(), |_| {})
}

fn train_checks(method: Method, dir: &Path) {
    let (profile, data) = smoke();
    let m = jobs::train_and_save(method, &profile, 0, &data, dir, Device::Cpu, |_| {}).unwrap();
    let (first, last) = (m.curve.first().unwrap(), m.curve.last().unwrap());
    assert_eq!(first.step, 0);
    assert_eq!(last.step, profile.settings(method).steps);
    // The smoke BPTT curve is noisy (a few hundred unrolled samples, 120 steps), so the fall is
    // judged at its best point, and the last point must still be below the first.
    let best = m.curve.iter().map(|p| p.val_loss).fold(f64::INFINITY, f64::min);
    assert!(
        best < 0.8 * first.val_loss && last.val_loss < first.val_loss,
        "{}: validation loss {} -> best {best}, last {} did not fall",
        method.name(),
        first.val_loss,
        last.val_loss
    );
    assert!(m.samples_per_s > 0.0 && m.curve.iter().skip(1).all(|p| p.train_loss.is_some_and(f64::is_finite)));
    assert_eq!(checkpoint::status(dir, method, &profile, 0), Ok(()));
    // Another seed has no checkpoint; a longer profile makes this one stale.
    assert!(checkpoint::status(dir, method, &profile, 1).is_err());
    let mut longer = profile.clone();
    longer.bc.steps += 1;
    longer.bptt.steps += 1;
    let why = checkpoint::status(dir, method, &longer, 0).unwrap_err();
    assert!(matches!(&why, checkpoint::Unusable::Stale(w) if w.contains("config hash")), "{why}");
    assert_eq!(checkpoint::status(dir, method, &profile, 1), Err(checkpoint::Unusable::Missing));
}

#[test]
fn bc_perturb_smoke_trains_plans_and_exports_to_torchscript() {
    let dir = tempfile::tempdir().unwrap();
    train_checks(Method::BcPerturb, dir.path());
    let scenes = heldout(2);
    let mut planner = LearnedPlanner::new(Method::BcPerturb, dir.path().into(), "smoke".into(), Device::Cpu);
    let runs = closed_loop(&mut planner, &scenes);
    for (r, s) in runs.iter().zip(&scenes) {
        assert_eq!(r.error, None);
        assert_eq!(r.poses.len(), s.frames.len());
    }
    // The same checkpoint as TorchScript plans identically.
    let loaded = checkpoint::load(dir.path(), "bc-perturb", "smoke", 0, Device::Cpu).unwrap();
    let path = dir.path().join("bc.pt");
    learned::torchscript::export(&loaded.net, Method::BcPerturb, &path).unwrap();
    let name = format!("torchscript:{}", path.display());
    let mut ts = TorchScriptPlanner::load(&name, path.clone(), Device::Cpu).unwrap();
    // Same views, same plans (compared frame by frame: in closed loop a last-bit difference
    // would grow along the rollout).
    let s = &scenes[0];
    let history: Vec<EgoPose> = s.frames.iter().map(|f| EgoPose::from(&f.ego)).collect();
    planner.reset(&[], 0).unwrap();
    for t in [0, 7, 60, 200] {
        let views: Vec<EgoView<'_>> = (0..3).map(|k| EgoView::new(s, k, t, &history[..=t])).collect();
        let (a, b) = (planner.plan(&views).unwrap(), ts.plan(&views).unwrap());
        for (pa, pb) in a.iter().zip(&b) {
            let (Plan::Trajectory(ta), Plan::Trajectory(tb)) = (pa, pb) else { panic!("trajectories") };
            assert_eq!(ta.len(), 12);
            assert_eq!(ta.len(), tb.len());
            for (x, y) in ta.iter().zip(tb) {
                let d = (x.x - y.x).abs().max((x.y - y.y).abs()).max((x.yaw_rad - y.yaw_rad).abs());
                assert!(d < 1e-4, "frame {t}: TorchScript {y:?} vs checkpoint {x:?}");
            }
        }
    }
    let again = closed_loop(&mut ts, &scenes);
    assert!(again.iter().all(|r| r.error.is_none()));

    // A damaged weights file is refused, with the file named.
    let (weights, _) = checkpoint::paths(dir.path(), "bc-perturb", "smoke", 0);
    let mut bytes = std::fs::read(&weights).unwrap();
    let n = bytes.len();
    bytes[n - 3] ^= 0x55;
    std::fs::write(&weights, bytes).unwrap();
    let profile = Profile::named("smoke").unwrap();
    assert!(checkpoint::status(dir.path(), Method::BcPerturb, &profile, 0).is_err());
    let err = checkpoint::load(dir.path(), "bc-perturb", "smoke", 0, Device::Cpu).err().unwrap().to_string();
    assert!(err.contains("bc-perturb-smoke-seed0.safetensors") && err.contains("hash"), "{err}");
    let mut fresh = LearnedPlanner::new(Method::BcPerturb, dir.path().into(), "smoke".into(), Device::Cpu);
    let err = fresh.reset(&[], 0).unwrap_err().to_string();
    assert!(err.contains("bench train --planner bc-perturb"), "{err}");
}

#[test]
fn closed_loop_validation_keeps_the_weights_of_the_best_point() {
    let (mut profile, data) = smoke();
    profile.closed_loop_points = 3;
    let dir = tempfile::tempdir().unwrap();
    let m = jobs::train_and_save(Method::BcPerturb, &profile, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap();
    let points: Vec<(usize, &learned::validation::ClosedLoopPoint)> =
        m.curve.iter().filter_map(|p| p.closed_loop.as_ref().map(|c| (p.step, c))).collect();
    let steps = profile.bc.steps;
    assert!(points.len() >= 3, "{points:?}");
    assert_eq!((points[0].0, points.last().unwrap().0), (0, steps));
    assert!(points.iter().all(|(_, c)| c.scenes == data.val.len()));
    let kept = m.kept_step.expect("the kept step is recorded");
    let best = points.iter().find(|(s, _)| *s == kept).expect("a closed-loop point").1;
    assert!(points.iter().all(|(_, c)| !learned::validation::better_closed_loop(c, best)));
    // The saved weights drive the validation scenes exactly as the kept point did.
    let loaded = checkpoint::load(dir.path(), "bc-perturb", "smoke", 0, Device::Cpu).unwrap();
    let mut planner =
        learned::validation::TrainingPlanner::copy_of(Method::BcPerturb, loaded.net.config, &loaded.vs).unwrap();
    assert_eq!(&learned::validation::closed_loop_point(&mut planner, &data.val, true), best);
    // Without closed-loop points the last weights are kept and none is recorded.
    let plain = Profile::named("smoke").unwrap();
    assert_eq!(plain.closed_loop_points, 0);
    assert!(!plain.differences().iter().any(|d| d.contains("closed-loop validation point")));
    assert!(profile.differences().iter().any(|d| d.contains("closed-loop validation point")));
}

#[test]
fn the_moving_average_of_the_weights_is_what_is_validated_and_kept() {
    let (mut profile, data) = smoke();
    profile.closed_loop_points = 3;
    let raw_hash = profile.config_hash(Method::BcPerturb);
    profile.weight_ema = 0.9;
    assert_ne!(profile.config_hash(Method::BcPerturb), raw_hash, "the average decides the weights");
    assert!(profile.differences().iter().any(|d| d.contains("moving average")));
    let dir = tempfile::tempdir().unwrap();
    let m = jobs::train_and_save(Method::BcPerturb, &profile, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap();
    let kept = m.kept_step.expect("a kept step");
    let best = m.curve.iter().find(|p| p.step == kept).and_then(|p| p.closed_loop.clone()).unwrap();
    let loaded = checkpoint::load(dir.path(), "bc-perturb", "smoke", 0, Device::Cpu).unwrap();
    let mut planner =
        learned::validation::TrainingPlanner::copy_of(Method::BcPerturb, loaded.net.config, &loaded.vs).unwrap();
    assert_eq!(learned::validation::closed_loop_point(&mut planner, &data.val, true), best);
    // Without closed-loop selection the average itself is kept, not the last weights: the same
    // seed trained without it ends elsewhere.
    let last = |ema: f64| {
        let dir = tempfile::tempdir().unwrap();
        let mut p = profile.clone();
        (p.closed_loop_points, p.weight_ema) = (0, ema);
        jobs::train_and_save(Method::BcPerturb, &p, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap();
        checkpoint::load(dir.path(), "bc-perturb", "smoke", 0, Device::Cpu).unwrap()
    };
    let (averaged, other) = (last(0.9), last(0.0));
    let differ = averaged.vs.variables().iter().any(|(name, v)| {
        let w = &other.vs.variables()[name];
        (v - w).abs().max().double_value(&[]) > 1e-6
    });
    assert!(differ, "the average and the raw weights are the same");
}

#[test]
fn bptt_smoke_trains_and_plans_one_bounded_step() {
    let dir = tempfile::tempdir().unwrap();
    train_checks(Method::Bptt, dir.path());
    let scenes = heldout(1);
    let mut planner = LearnedPlanner::new(Method::Bptt, dir.path().into(), "smoke".into(), Device::Cpu);
    planner.reset(&[], 0).unwrap();
    let s = &scenes[0];
    let history = view_inputs(s);
    let plans = planner.plan(&[EgoView::new(s, 0, 5, &history)]).unwrap();
    match &plans[0] {
        Plan::Trajectory(t) => {
            assert_eq!(t.len(), 1);
            assert!(t[0].yaw_rad.abs() <= learned::decode::UNROLL_MAX_YAW_RAD + 1e-6);
        }
        p => panic!("expected a one-step trajectory, got {p:?}"),
    }
    let runs = closed_loop(&mut planner, &scenes);
    assert_eq!(runs[0].error, None);
}

/// The logged ego history of `s` up to frame 5, for views at frame 5.
fn view_inputs(s: &Scene) -> Vec<EgoPose> {
    s.frames[..=5].iter().map(|f| EgoPose::from(&f.ego)).collect()
}

#[test]
fn a_hand_made_torchscript_module_plans_and_a_wrong_shape_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let example = [
        Tensor::zeros([2, 81, 20, 3], (Kind::Float, Device::Cpu)),
        Tensor::zeros([2, 81, 20], (Kind::Float, Device::Cpu)),
        Tensor::zeros([2, 81], (Kind::Int64, Device::Cpu)),
    ];
    // "Repeat the last step": the next pose is minus the previous one (ego element, point 1).
    let repeat = dir.path().join("repeat.pt");
    let mut f = |x: &[Tensor]| {
        let prev = x[0].select(1, 0).select(1, 1); // [B, 3]
        vec![(-prev).unsqueeze(1)]
    };
    CModule::create_by_tracing("repeat", "forward", &example, &mut f).unwrap().save(&repeat).unwrap();
    let scenes = heldout(1);
    let s = &scenes[0];
    let history = view_inputs(s);
    let mut p = TorchScriptPlanner::load("torchscript:repeat", repeat, Device::Cpu).unwrap();
    let plans = p.plan(&[EgoView::new(s, 0, 5, &history), EgoView::new(s, 1, 5, &history)]).unwrap();
    let prev = harness::kinematics::to_local(&history[5], history[4].position, history[4].yaw_rad);
    let want = LocalPose { x: -prev.x, y: -prev.y, yaw_rad: -prev.yaw_rad };
    for plan in plans {
        let Plan::Trajectory(t) = plan else { panic!("a trajectory") };
        assert_eq!(t.len(), 1);
        assert!(
            (t[0].x - want.x).abs() < 1e-5
                && (t[0].y - want.y).abs() < 1e-5
                && (t[0].yaw_rad - want.yaw_rad).abs() < 1e-5
        );
    }

    // Poses with four columns: refused with the shape in the message.
    let wrong = dir.path().join("wrong.pt");
    let mut g = |x: &[Tensor]| vec![Tensor::cat(&[x[0].select(1, 0), x[0].select(1, 0).narrow(2, 0, 1)], 2)];
    CModule::create_by_tracing("wrong", "forward", &example, &mut g).unwrap().save(&wrong).unwrap();
    let mut p = TorchScriptPlanner::load("torchscript:wrong", wrong, Device::Cpu).unwrap();
    let err = p.plan(&[EgoView::new(s, 0, 5, &history)]).unwrap_err().to_string();
    assert!(err.contains("[B, T, 3]") && err.contains("[1, 20, 4]"), "{err}");

    // A file that is not TorchScript is refused when the planner is built.
    let junk = dir.path().join("junk.pt");
    std::fs::write(&junk, b"not a module").unwrap();
    let err = TorchScriptPlanner::load("torchscript:junk", junk, Device::Cpu).err().unwrap().to_string();
    assert!(err.contains("junk.pt") && err.contains("cannot load TorchScript"), "{err}");
}

/// A split larger than the profile's window trains window by window: BC-perturb's loss still
/// falls, SAC starts from it and moves its episodes to the second window, and the data hash is
/// the resident split's.
#[test]
fn a_streamed_split_trains_window_by_window() {
    let (whole, resident) = smoke();
    let mut profile = whole.clone();
    profile.resident_scenes = 2;
    let data = checkpoint::training_data(&profile, None).unwrap();
    assert!(data.train.is_streamed() && data.train.windows() == 2);
    assert_eq!(data.hash, resident.hash);
    let dir = tempfile::tempdir().unwrap();
    let bc = jobs::train_and_save(Method::BcPerturb, &profile, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap();
    let (first, last) = (bc.curve.first().unwrap(), bc.curve.last().unwrap());
    assert!(last.val_loss < 0.8 * first.val_loss, "streamed BC-perturb: {} -> {}", first.val_loss, last.val_loss);
    assert_ne!(bc.config_hash, whole.config_hash(Method::BcPerturb), "the window is part of a streamed config");
    let sac = jobs::train_and_save(Method::Sac, &profile, 0, &data, dir.path(), Device::Cpu, |_| {}).unwrap();
    assert_eq!(sac.data_hash, resident.hash);
    assert_eq!(checkpoint::status(dir.path(), Method::Sac, &profile, 0), Ok(()));
}
