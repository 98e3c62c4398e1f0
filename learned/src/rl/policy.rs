//! An RL planner in closed loop: the frozen backbone encodes each view, the actor's mean action
//! tanh(μ) is executed as a control. Also the closed-loop validation points of training curves.

use std::path::Path;

use harness::kinematics::KinematicLimits;
use harness::runner::{simulate, SimConfig};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use scenarios::Scene;
use serde::{Deserialize, Serialize};
use tch::{nn, Device, Tensor};

use crate::checkpoint::{self, Manifest};
use crate::model::Backbone;
use crate::observation::ObsInput;
use crate::profile::{Method, Profile};

use super::env::{reward, to_control};
use super::nets::{to_actions, Actor, Encoder};

/// A trained RL policy: frozen backbone and actor, owned (so it can be a [`Planner`]).
pub struct RlPolicy {
    name: String,
    _vs: nn::VarStore,
    backbone: Backbone,
    actor: Actor,
    limits: KinematicLimits,
    device: Device,
}

impl RlPolicy {
    /// Builds the backbone and actor of `profile` and fills them from `tensors` (names
    /// `backbone.*`, `actor.*`; others are ignored). `name` is the planner's name.
    pub fn from_tensors(
        name: &str,
        tensors: &[(String, Tensor)],
        profile: &Profile,
        device: Device,
    ) -> Result<Self, String> {
        let mut vs = nn::VarStore::new(device);
        let backbone = Backbone::new(&(vs.root() / "backbone"), profile.backbone_for(Method::BcPerturb));
        let width = backbone.config.d_model + 1;
        let actor = Actor::new(
            &(vs.root() / "actor"),
            width,
            profile.rl.hidden,
            profile.rl.residual_actor,
            profile.rl.log_std0,
        );
        let given: std::collections::HashMap<&str, &Tensor> = tensors.iter().map(|(k, v)| (k.as_str(), v)).collect();
        tch::no_grad(|| {
            for (var_name, mut var) in vs.variables() {
                let src = given.get(var_name.as_str()).ok_or_else(|| format!("the weights lack `{var_name}`"))?;
                if src.size() != var.size() {
                    return Err(format!("`{var_name}` has shape {:?}, the profile wants {:?}", src.size(), var.size()));
                }
                var.copy_(&src.to_device(device));
            }
            Ok(())
        })?;
        vs.freeze();
        Ok(RlPolicy { name: name.into(), _vs: vs, backbone, actor, limits: KinematicLimits::DEFAULT, device })
    }

    /// Loads the checkpoint of RL `method` under `profile` for `seed` from `dir`, if it can be
    /// used ([`checkpoint::status`] says why not), with its manifest.
    pub fn load_usable(
        dir: &Path,
        method: Method,
        profile: &Profile,
        seed: u64,
        device: Device,
    ) -> Result<(Self, Manifest), String> {
        let (weights, manifest) = checkpoint::read_checked(dir, method, profile, seed)?;
        let tensors = Tensor::read_safetensors(&weights).map_err(|e| format!("{}: {e}", weights.display()))?;
        let policy = Self::from_tensors(method.name(), &tensors, &manifest.config, device)
            .map_err(|e| format!("{}: {e}", weights.display()))?;
        Ok((policy, manifest))
    }

    /// The deterministic controls tanh(μ) for `inputs` (time step `dt_s`).
    pub fn act(&self, inputs: &[ObsInput<'_>], dt_s: f64) -> Vec<harness::kinematics::Action> {
        let encoder = Encoder { backbone: &self.backbone, limits: self.limits, device: self.device };
        let s = encoder.encode(inputs, dt_s);
        let a = tch::no_grad(|| self.actor.mean_action(&s));
        to_actions(&a).into_iter().map(|a| to_control(a, &self.limits)).collect()
    }
}

impl Planner for RlPolicy {
    fn name(&self) -> &str {
        &self.name
    }
    fn reset(&mut self, _scenes: &[SceneInfo], _seed: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    /// One control per view; the views of a lockstep batch share the time step of the first.
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        let Some(first) = views.first() else { return Ok(Vec::new()) };
        let inputs: Vec<ObsInput<'_>> = views.iter().map(ObsInput::from_view).collect();
        Ok(self.act(&inputs, first.dt_s()).into_iter().map(Plan::Action).collect())
    }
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
            run.poses.iter().enumerate().skip(1).map(|(t, p)| reward(scene, t, p).value).sum::<f64>() / n;
    }
    point
}
