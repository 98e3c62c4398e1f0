//! The RL planners of the SoftCTRL paper — PPO, SAC, SAC-ExKL and SAC-ImKL — trained on the
//! harness's own simulator ([`env`]) from the BC-perturb checkpoint of their seed ([`nets`]):
//! the BC-perturb backbone, frozen, encodes every state, and its plan through the inverse
//! dynamics is the reference policy π0. The objectives are in [`crate::rl_losses`].
//!
//! - SAC family ([`sac`]): replay buffer of encoded transitions, twin critics with target
//!   networks (polyak ρ), squashed Gaussian actor; SAC and SAC-ExKL tune the entropy
//!   temperature, SAC-ImKL keeps τ fixed.
//! - PPO ([`ppo`]): rollouts of whole episodes, GAE, clipped surrogate, actor and value heads on
//!   the shared frozen features.
//! - Episodes end at a time limit only, so every target bootstraps from the next state.
//! - Every `eval_every` environment steps the deterministic policy drives whole validation
//!   scenes in the harness's closed loop ([`crate::validation::closed_loop_point`]): failures, colliding
//!   frames, D2R and mean return make the training curve (the paper's Fig. 4–5).

pub mod env;
pub mod nets;
pub mod policy;
pub mod ppo;
pub mod sac;

use std::time::Instant;

use scenarios::Scene;
use tch::{Device, Tensor};

use crate::checkpoint::Loaded;
use crate::data::TrainScenes;
use crate::profile::{Method, Profile};
use crate::validation::{better_closed_loop, closed_loop_point, ClosedLoopPoint, CurvePoint, TrainEvent};
use crate::TrainError;

pub use policy::RlPolicy;

pub use crate::profile::RL_CODE_VERSION;

/// What a training loop returns: the named tensors of its heads, its curve and the environment
/// transitions it collected.
pub(crate) type LoopOutput = (Vec<(String, Tensor)>, Vec<CurvePoint>, usize);

/// A trained RL planner: its tensors (frozen backbone, actor, critics), curve and speed.
pub struct RlTrained {
    /// Named tensors to save: `backbone.*`, `actor.*`, `critic.*`.
    pub tensors: Vec<(String, Tensor)>,
    /// The training curve.
    pub curve: Vec<CurvePoint>,
    /// Environment transitions per second over the whole run.
    pub samples_per_s: f64,
    /// Wall time, s.
    pub seconds: f64,
    /// The step of the closed-loop validation point whose actor was saved (the first with the
    /// fewest failures, [`crate::train::better_closed_loop`]).
    pub kept_step: Option<usize>,
}

/// Trains RL `method` under `profile` with `seed` on `train` scenes (window by window when they
/// are streamed: the episodes move to the next window as the steps reach it) from the BC-perturb
/// checkpoint `bc` of that seed; the curve's closed-loop points drive `val` scenes.
#[allow(clippy::too_many_arguments)]
pub fn train(
    method: Method,
    profile: &Profile,
    seed: u64,
    train: &TrainScenes,
    val: &[Scene],
    device: Device,
    bc: &Loaded,
    on_event: impl FnMut(TrainEvent<'_>),
) -> Result<RlTrained, TrainError> {
    let started = Instant::now();
    let encoder = nets::Encoder { backbone: &bc.net, limits: harness::kinematics::KinematicLimits::DEFAULT, device };
    let val = &val[..profile.rl.eval_scenes.min(val.len())];
    let backbone = named(&bc.vs, "backbone");
    // A validation point: the actor as it is now, in an owned policy, through the harness. The
    // heads of the best point so far are kept (the first with the fewest failures).
    let mut best: Option<(ClosedLoopPoint, Vec<(String, Tensor)>)> = None;
    let mut validate = |actor_vs: &tch::nn::VarStore| {
        let heads = named(actor_vs, "");
        let mut tensors: Vec<(String, Tensor)> = backbone.iter().map(|(k, v)| (k.clone(), v.shallow_clone())).collect();
        tensors.extend(heads.iter().map(|(k, v)| (k.clone(), v.shallow_clone())));
        let mut policy = RlPolicy::from_tensors(method.name(), &tensors, profile, device)
            .expect("the policy of the training run has the profile's shapes");
        let point = closed_loop_point(&mut policy, val, profile.route);
        if best.as_ref().is_none_or(|(b, _)| better_closed_loop(&point, b)) {
            best = Some((point.clone(), heads));
        }
        point
    };
    let (tensors, curve, transitions) = match method {
        Method::Ppo => ppo::train(profile, seed, train, &mut validate, &encoder, on_event)?,
        Method::Sac | Method::SacExkl | Method::SacImkl => {
            sac::train(method, profile, seed, train, &mut validate, &encoder, on_event)?
        }
        Method::BcPerturb | Method::Bptt => {
            return Err(TrainError::Data(format!("{} is not an RL planner", method.name())))
        }
    };
    // The kept point's heads replace the last ones (for SAC the actor: its critics and
    // temperature stay the last step's; for PPO actor and value together).
    let kept = best.map(|(point, heads)| {
        let step = curve.iter().find(|p| p.closed_loop.as_ref() == Some(&point)).map(|p| p.step);
        (step, heads)
    });
    let mut tensors = tensors;
    let mut kept_step = None;
    if let Some((step, heads)) = kept {
        for (name, t) in heads {
            if let Some(slot) = tensors.iter_mut().find(|(k, _)| *k == name) {
                slot.1 = t;
            }
        }
        kept_step = step;
    }
    let mut all = backbone;
    all.extend(tensors);
    all.sort_by(|a, b| a.0.cmp(&b.0));
    let seconds = started.elapsed().as_secs_f64();
    Ok(RlTrained { tensors: all, curve, samples_per_s: transitions as f64 / seconds.max(1e-9), seconds, kept_step })
}

/// Every variable of `vs` with `prefix.` before its name, detached copies.
/// (An empty prefix keeps the names as they are.)
pub(crate) fn named(vs: &tch::nn::VarStore, prefix: &str) -> Vec<(String, Tensor)> {
    vs.variables()
        .into_iter()
        .map(|(k, v)| (if prefix.is_empty() { k } else { format!("{prefix}.{k}") }, v.detach().copy()))
        .collect()
}

/// The training curve of an RL loop as it grows: the losses since the last point, and when and at
/// which step that point was.
pub(crate) struct CurveLog {
    pub(crate) curve: Vec<CurvePoint>,
    pub(crate) losses: Vec<f64>,
    since: (Instant, usize),
}

impl CurveLog {
    pub(crate) fn new() -> Self {
        CurveLog { curve: Vec::new(), losses: Vec::new(), since: (Instant::now(), 0) }
    }

    /// Adds the closed-loop validation `point` at `step` (with the mean loss and the rate since
    /// the previous point) and reports it.
    pub(crate) fn add(&mut self, step: usize, point: ClosedLoopPoint, on_event: &mut impl FnMut(TrainEvent<'_>)) {
        let train_loss = (!self.losses.is_empty()).then(|| self.losses.iter().sum::<f64>() / self.losses.len() as f64);
        self.losses.clear();
        let rate = (step - self.since.1) as f64 / self.since.0.elapsed().as_secs_f64().max(1e-9);
        self.since = (Instant::now(), step);
        let p = CurvePoint {
            step,
            train_loss,
            val_loss: -point.mean_return,
            samples_per_s: rate,
            closed_loop: Some(point),
        };
        on_event(TrainEvent::Curve(&p));
        self.curve.push(p);
    }
}
