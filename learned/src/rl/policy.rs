//! An RL planner in closed loop: the frozen backbone encodes each view, the actor's mean action
//! tanh(μ) is executed as a control. Also the closed-loop validation points of training curves.

use std::path::Path;

use harness::kinematics::KinematicLimits;
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use tch::{nn, Device, Tensor};

use crate::checkpoint::{self, Manifest};
use crate::model::Backbone;
use crate::observation::ObsInput;
use crate::profile::{Method, Profile};

use super::env::to_control;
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

/// Weights that do not fit the networks of a profile.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WeightsError {
    /// A parameter the networks have is not in the weights.
    #[error("the weights lack `{0}`")]
    Missing(String),
    /// A parameter has another shape than the profile's networks.
    #[error("`{name}` has shape {got:?}, the profile wants {want:?}")]
    Shape {
        /// The parameter.
        name: String,
        /// Its shape in the weights.
        got: Vec<i64>,
        /// The networks' shape.
        want: Vec<i64>,
    },
}

impl RlPolicy {
    /// Builds the backbone and actor of `profile` and fills them from `tensors` (names
    /// `backbone.*`, `actor.*`; others are ignored). `name` is the planner's name.
    pub fn from_tensors(
        name: &str,
        tensors: &[(String, Tensor)],
        profile: &Profile,
        device: Device,
    ) -> Result<Self, WeightsError> {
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
                let src = given.get(var_name.as_str()).ok_or_else(|| WeightsError::Missing(var_name.clone()))?;
                if src.size() != var.size() {
                    return Err(WeightsError::Shape { name: var_name.clone(), got: src.size(), want: var.size() });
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
    ) -> Result<(Self, Manifest), checkpoint::Unusable> {
        let (weights, manifest) = checkpoint::read_checked(dir, method, profile, seed)?;
        let damaged = |e: &dyn std::fmt::Display| checkpoint::Unusable::Damaged(format!("{}: {e}", weights.display()));
        let tensors = Tensor::read_safetensors(&weights).map_err(|e| damaged(&e))?;
        let policy = Self::from_tensors(method.name(), &tensors, &manifest.config, device).map_err(|e| damaged(&e))?;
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
