//! The learned planners in closed loop: one forward pass per lockstep frame for every active scene.

use std::collections::HashMap;
use std::path::PathBuf;

use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use tch::Device;

use crate::checkpoint::{self, Loaded};
use crate::observation::ObservationBatch;
use crate::profile::{Method, Profile};
use crate::validation::plan_imitation;

/// A checkpoint loaded for planning.
enum Net {
    /// BC-perturb or BPTT: a trajectory network.
    Imitation(Box<Loaded>),
    /// An RL planner: frozen backbone and actor.
    Rl(Box<crate::rl::RlPolicy>),
}

/// A trained planner of this crate (any [`Method`]); each seed of a run uses the checkpoint of
/// that seed.
pub struct LearnedPlanner {
    method: Method,
    models: PathBuf,
    profile: String,
    device: Device,
    loaded: HashMap<u64, Net>,
    current: Option<u64>,
    /// The observations, rebuilt in place each frame.
    batch: ObservationBatch,
}

impl LearnedPlanner {
    /// The planner `method` with checkpoints of `profile` from `models`, run on `device`.
    /// Checkpoints are loaded when a seed starts ([`Planner::reset`]).
    pub fn new(method: Method, models: PathBuf, profile: String, device: Device) -> Self {
        LearnedPlanner {
            method,
            models,
            profile,
            device,
            loaded: HashMap::new(),
            current: None,
            batch: ObservationBatch::default(),
        }
    }

    fn fail(&self, reason: impl std::fmt::Display) -> PlannerError {
        PlannerError::Failed { name: self.method.name().into(), reason: reason.to_string() }
    }
}

impl Planner for LearnedPlanner {
    fn name(&self) -> &str {
        self.method.name()
    }

    fn reset(&mut self, _scenes: &[SceneInfo], seed: u64) -> Result<(), PlannerError> {
        if !self.loaded.contains_key(&seed) {
            let unavailable = |reason: String| PlannerError::Unavailable { name: self.method.name().into(), reason };
            let profile = Profile::named(&self.profile).map_err(|e| unavailable(e.to_string()))?;
            let loaded = if self.method.is_rl() {
                crate::rl::RlPolicy::load_usable(&self.models, self.method, &profile, seed, self.device)
                    .map(|(p, _)| Net::Rl(Box::new(p)))
            } else {
                checkpoint::load_usable(&self.models, self.method, &profile, seed, self.device)
                    .map(|l| Net::Imitation(Box::new(l)))
            };
            let l = loaded.map_err(|why| {
                unavailable(format!(
                    "checkpoint for seed {seed}, profile {}, in {}: {why}; run `bench train --planner {} --seeds {seed} --profile {} --models {}`",
                    self.profile,
                    self.models.display(),
                    self.method.name(),
                    self.profile,
                    self.models.display()
                ))
            })?;
            self.loaded.insert(seed, l);
        }
        self.current = Some(seed);
        Ok(())
    }

    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        let seed = self.current.ok_or_else(|| self.fail("plan before reset"))?;
        let net = match self.loaded.get_mut(&seed) {
            Some(Net::Imitation(l)) => &l.net,
            Some(Net::Rl(policy)) => return policy.plan(views),
            None => return Err(self.fail("plan before reset")),
        };
        plan_imitation(net, self.method, &mut self.batch, self.device, views).map_err(|e| self.fail(e))
    }
}
