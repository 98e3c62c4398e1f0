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
