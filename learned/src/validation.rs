//! What a training run reports as it goes: the points of its curve (losses, and closed-loop
//! validation), and the closed-loop validation itself: the network of a training run, copied and
//! driven as a planner through the harness over whole validation scenes, scored as `bench run`
//! scores. Both trainers keep the weights of the point with the fewest failures.

use harness::runner::{simulate, SimConfig};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use scenarios::Scene;
use serde::{Deserialize, Serialize};
use tch::Device;

use crate::decode::{bc_execution, decode_open_loop, decode_unroll_step, trajectories};
use crate::model::observation_tensors;
use crate::observation::{ObsInput, ObservationBatch};
use crate::profile::Method;

/// One point of a loss curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Optimiser steps done.
    pub step: usize,
    /// Mean training loss over the steps since the previous point (none at step 0).
    pub train_loss: Option<f64>,
    /// Loss on the fixed validation batch.
    pub val_loss: f64,
    /// Training samples per second since the previous point (RL: environment transitions).
    pub samples_per_s: f64,
    /// RL planners: the deterministic policy driving whole validation scenes in closed loop
    /// (their `val_loss` is minus its mean return).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop: Option<ClosedLoopPoint>,
    /// BC-perturb with closed-loop data aggregation: the states aggregated so far, after the
    /// round this point started (none where the point started no round).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aggregated_states: Option<usize>,
}

/// What a training run reports as it goes.
pub enum TrainEvent<'a> {
    /// An optimiser step finished.
    Step {
        /// Steps done.
        done: usize,
        /// Its loss.
        loss: f64,
    },
    /// A validation point.
    Curve(&'a CurvePoint),
}

/// The closed-loop validation of a policy at one point of training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoopPoint {
    /// Validation scenes driven (whole scenes, no resets).
    pub scenes: usize,
    /// The paper's Failure summed over the scenes.
    pub failures: usize,
    /// Frames with a collision of any type, summed over the scenes.
    pub collision_frames: usize,
    /// Mean distance to the logged path, m.
    pub d2r_mean_m: f64,
    /// Mean over scenes of the undiscounted sum of the training reward.
    pub mean_return: f64,
    /// The failures by kind: scenes with D2R over its bound, and with front, rear and side
    /// collisions (they sum to `failures`).
    #[serde(default)]
    pub by_kind: FailureKinds,
}

/// Failures of a closed-loop validation by kind (the paper's Failure is their sum).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FailureKinds {
    /// Scenes whose distance to the logged path broke its bound.
    pub d2r: usize,
    /// Scenes with a front collision.
    pub front: usize,
    /// Scenes with a rear collision.
    pub rear: usize,
    /// Scenes with a side collision.
    pub side: usize,
}

/// Whether closed-loop validation point `a` is better than `b`: fewer failures, then fewer
/// colliding frames, then a smaller mean distance to the logged path.
pub fn better_closed_loop(a: &ClosedLoopPoint, b: &ClosedLoopPoint) -> bool {
    (a.failures, a.collision_frames).cmp(&(b.failures, b.collision_frames)).then(a.d2r_mean_m.total_cmp(&b.d2r_mean_m))
        == std::cmp::Ordering::Less
}

/// Drives `scenes` whole with the deterministic policy `planner` and scores it, showing it the
/// route and goal or not (`route`, as `bench run --route`).
///
/// No step budget: the budget guards a benchmark against a planner that hangs, but here the
/// planner is the training run's own policy, and a wall-clock limit would make the curve depend
/// on the machine's load (a busy machine failed every validation scene of a frame).
pub fn closed_loop_point(planner: &mut dyn Planner, scenes: &[Scene], route: bool) -> ClosedLoopPoint {
    let indexed: Vec<(usize, &Scene)> = scenes.iter().enumerate().collect();
    let config = SimConfig { step_budget: std::time::Duration::MAX, route, ..SimConfig::default() };
    let runs = simulate(planner, &indexed, 0, &config, |_| {});
    let n = runs.len().max(1) as f64;
    let mut point = ClosedLoopPoint {
        scenes: runs.len(),
        failures: 0,
        collision_frames: 0,
        d2r_mean_m: 0.0,
        mean_return: 0.0,
        by_kind: FailureKinds::default(),
    };
    for (run, scene) in runs.iter().zip(scenes) {
        let m = &run.metrics;
        point.failures += m.failure();
        let k = &mut point.by_kind;
        k.d2r += m.d2r_fail as usize;
        k.front += m.cf_fail() as usize;
        k.rear += m.cr_fail() as usize;
        k.side += m.cs_fail() as usize;
        point.collision_frames += run.metrics.cl_frames();
        point.d2r_mean_m += run.metrics.d2r_mean_m / n;
        point.mean_return +=
            run.poses.iter().enumerate().skip(1).map(|(t, p)| harness::reward::reward(scene, t, p).value).sum::<f64>()
                / n;
    }
    point
}

/// Closed-loop data aggregation ([`crate::profile::Aggregation`]): drives the scenes `chosen`
/// (indices into `scenes`) whole with `planner`, as [`closed_loop_point`] does, and returns each
/// frame of theirs that has a full `horizon` after it ([`crate::samples::sample_refs`]) with the
/// driven ego state as an offset from the log, where the state is within `bounds` of the logged
/// pose (farther, the recovery to the log is no target a planner could follow). In scene order,
/// then frame order.
pub fn closed_loop_states(
    planner: &mut dyn Planner,
    scenes: &[Scene],
    chosen: &[usize],
    horizon: usize,
    route: bool,
    bounds: &crate::profile::Aggregation,
) -> Vec<(crate::samples::SampleRef, crate::samples::Offset)> {
    let indexed: Vec<(usize, &Scene)> = chosen.iter().map(|&i| (i, &scenes[i])).collect();
    let config = SimConfig { step_budget: std::time::Duration::MAX, route, ..SimConfig::default() };
    let mut runs = simulate(planner, &indexed, 0, &config, |_| {});
    runs.sort_by_key(|r| r.scene_index);
    let mut out = Vec::new();
    for run in &runs {
        let scene = &scenes[run.scene_index];
        let last = scene.frames.len().saturating_sub(horizon);
        for (t, pose) in run.poses.iter().enumerate().take(last).skip(1) {
            let off = crate::samples::offset_from_log(scene, t, pose);
            if off.longitudinal_m.abs() <= bounds.max_longitudinal_m
                && off.lateral_m.abs() <= bounds.max_lateral_m
                && off.yaw_rad.abs() <= bounds.max_yaw_rad
            {
                out.push((crate::samples::SampleRef { scene: run.scene_index, frame: t }, off));
            }
        }
    }
    out
}

/// One lockstep frame of an imitation network (BC-perturb or BPTT): the observations of `views`
/// rebuilt into `batch`, one forward pass, the plans.
pub fn plan_imitation(
    net: &crate::model::Backbone,
    method: Method,
    batch: &mut ObservationBatch,
    device: Device,
    views: &[EgoView<'_>],
) -> Result<Vec<Plan>, crate::decode::DecodeError> {
    let inputs: Vec<ObsInput<'_>> = views.iter().map(ObsInput::from_view).collect();
    batch.rebuild(&inputs);
    let (p, a, t) = observation_tensors(batch, device);
    let decoded = tch::no_grad(|| {
        let out = net.forward(&p, &a, &t);
        match method {
            Method::BcPerturb => bc_execution(&decode_open_loop(&out)),
            Method::Bptt => decode_unroll_step(&out),
            rl => unreachable!("{} plans through its policy", rl.name()),
        }
    });
    trajectories(&decoded)
}

/// A copy of an imitation network that is still training, as a planner: the closed-loop
/// validation of BC-perturb and BPTT drives it through the harness exactly as [`LearnedPlanner`]
/// drives a saved checkpoint. (A planner is `Send`; the training run's own network is not shared.)
pub struct TrainingPlanner {
    method: Method,
    vs: tch::nn::VarStore,
    net: crate::model::Backbone,
    device: Device,
    batch: ObservationBatch,
}

impl TrainingPlanner {
    /// A planner with a copy of the weights in `vs`, a network of `method` with `config`.
    pub fn copy_of(
        method: Method,
        config: crate::model::BackboneConfig,
        vs: &tch::nn::VarStore,
    ) -> Result<Self, crate::TrainError> {
        let (own, net) = crate::model::copy_weights(config, vs)
            .map_err(|e| crate::TrainError::Torch(format!("copying the weights for validation: {e}")))?;
        Ok(TrainingPlanner { method, vs: own, net, device: vs.device(), batch: ObservationBatch::default() })
    }

    /// Its copy of the weights (what closed-loop validation keeps of its best point).
    pub fn into_weights(self) -> tch::nn::VarStore {
        self.vs
    }
}

impl Planner for TrainingPlanner {
    fn name(&self) -> &str {
        self.method.name()
    }

    fn reset(&mut self, _scenes: &[SceneInfo], _seed: u64) -> Result<(), PlannerError> {
        Ok(())
    }

    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        plan_imitation(&self.net, self.method, &mut self.batch, self.device, views)
            .map_err(|e| PlannerError::Failed { name: self.method.name().into(), reason: e.to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Aggregation;

    #[test]
    fn closed_loop_states_are_the_driven_poses_within_their_bounds() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 3).unwrap();
        let horizon = 12;
        let wide = Aggregation { max_longitudinal_m: 1e9, max_lateral_m: 1e9, max_yaw_rad: 4.0, ..Aggregation::OFF };
        // The zero control keeps the first speed and heading: it drifts off the log.
        let planner = &mut harness::perf::ZeroControl;
        let all = closed_loop_states(planner, &scenes, &[2, 0], horizon, true, &wide);
        let frames = |s: usize| scenes[s].frames.len() - horizon - 1;
        assert_eq!(all.len(), frames(0) + frames(2), "unbounded, every frame with a horizon is a state");
        assert!(all.windows(2).all(|w| (w[0].0.scene, w[0].0.frame) < (w[1].0.scene, w[1].0.frame)));
        assert_eq!((all[0].0.scene, all[0].0.frame), (0, 1));
        // The states are the driven poses: the same run, its poses as offsets.
        let indexed = [(0, &scenes[0])];
        let config = SimConfig { step_budget: std::time::Duration::MAX, ..SimConfig::default() };
        let run = &simulate(planner, &indexed, 0, &config, |_| {})[0];
        for (r, off) in all.iter().filter(|(r, _)| r.scene == 0) {
            assert_eq!(*off, crate::samples::offset_from_log(&scenes[0], r.frame, &run.poses[r.frame]));
        }
        let far = all.iter().filter(|(_, o)| o.longitudinal_m.abs() > 10.0 || o.lateral_m.abs() > 3.0).count();
        assert!(far > 0, "the zero control leaves the log by more than the cpu profile keeps");
        let bounds = Aggregation { max_longitudinal_m: 10.0, max_lateral_m: 3.0, max_yaw_rad: 0.8, ..Aggregation::OFF };
        let kept = closed_loop_states(planner, &scenes, &[2, 0], horizon, true, &bounds);
        let within = |o: &crate::samples::Offset| {
            o.longitudinal_m.abs() <= 10.0 && o.lateral_m.abs() <= 3.0 && o.yaw_rad.abs() <= 0.8
        };
        assert_eq!(kept, all.iter().filter(|(_, o)| within(o)).copied().collect::<Vec<_>>());
        assert!(!kept.is_empty());
    }
}
