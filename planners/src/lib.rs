//! # planners — the planners bench compares
//!
//! Every planner implements [`harness::Planner`]; [`create`] builds one by its registry name.
//! Today: the rule baselines — `log-replay` (the calibration row: the log itself),
//! `constant-velocity`, and `idm` (lane following with a leader, stopping for red lights); and
//! `exec:COMMAND`, a planner in another process in any language ([`exec`]); the learned planners
//! of the SoftCTRL paper (`all` = `bc-perturb`, `bptt`, `ppo`, `sac`, `sac-exkl`, `sac-imkl`;
//! crate `learned`, checkpoints from `bench train`);
//! and `torchscript:PATH`, a TorchScript module over the vectorized observation.
//!
//! ```
//! let mut p = planners::create("constant-velocity").unwrap();
//! assert_eq!(p.name(), "constant-velocity");
//! ```

mod baselines;
pub mod exec;
mod idm;

pub use baselines::{ConstantVelocity, LogReplay};
pub use idm::{IdmParams, IdmPlanner};

use std::path::PathBuf;

use harness::{Planner, PlannerError};

/// The rule baselines, in table order.
pub const BASELINES: [&str; 3] = ["log-replay", "constant-velocity", "idm"];
/// The learned planners of the paper, in table order; `all` names these.
pub const LEARNED: [&str; 6] = ["bc-perturb", "bptt", "ppo", "sac", "sac-exkl", "sac-imkl"];

/// Expands a `--planners` value (`all`, `baselines`, or names separated by commas) into registry
/// names. An `exec:COMMAND` entry runs to the end of the value (its command may hold commas), so
/// it comes last.
pub fn expand(spec: &str) -> Result<Vec<String>, PlannerError> {
    let mut out = Vec::new();
    let (names, exec) = match spec.find(exec::PREFIX) {
        Some(at) => (&spec[..at], Some(spec[at..].trim())),
        None => (spec, None),
    };
    for name in names.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        match name {
            "all" => out.extend(LEARNED.iter().map(|s| s.to_string())),
            "baselines" => out.extend(BASELINES.iter().map(|s| s.to_string())),
            n if BASELINES.contains(&n) || LEARNED.contains(&n) => out.push(n.to_string()),
            n if n.starts_with(learned::torchscript::PREFIX) && n.len() > learned::torchscript::PREFIX.len() => {
                out.push(n.to_string())
            }
            n => {
                return Err(PlannerError::Unavailable {
                    name: n.to_string(),
                    reason: format!(
                        "unknown planner; known: {}, {} (or `all`, `baselines`, `torchscript:PATH`, `exec:COMMAND`)",
                        BASELINES.join(", "),
                        LEARNED.join(", ")
                    ),
                })
            }
        }
    }
    if let Some(e) = exec {
        if e.len() == exec::PREFIX.len() {
            return Err(PlannerError::Unavailable { name: e.to_string(), reason: "exec: needs a command".into() });
        }
        out.push(e.to_string());
    }
    out.dedup();
    Ok(out)
}

/// Where the learned planners find their checkpoints, and where they run.
#[derive(Clone, Debug)]
pub struct Registry {
    /// Checkpoint folder (`bench train --models`).
    pub models: PathBuf,
    /// Training profile whose checkpoints are used.
    pub profile: String,
    /// libtorch device for learned and TorchScript planners.
    pub device: learned::tch::Device,
    /// The run's step budget: how long an `exec:` planner may take for one answer, unless
    /// `BENCH_EXEC_TIMEOUT_S` says otherwise ([`exec::answer_wait`]).
    pub step_budget: std::time::Duration,
}

impl Default for Registry {
    /// `models/`, the `cpu` profile, on the CPU, the simulator's default step budget.
    fn default() -> Self {
        Registry {
            models: PathBuf::from("models"),
            profile: "cpu".into(),
            device: learned::tch::Device::Cpu,
            step_budget: harness::runner::SimConfig::default().step_budget,
        }
    }
}

impl Registry {
    /// Builds the planner registered as `name`.
    pub fn create(&self, name: &str) -> Result<Box<dyn Planner>, PlannerError> {
        match name {
            "log-replay" => Ok(Box::new(LogReplay)),
            "constant-velocity" => Ok(Box::new(ConstantVelocity)),
            "idm" => Ok(Box::new(IdmPlanner::new(IdmParams::default()))),
            n if n.starts_with(exec::PREFIX) => {
                let wait = exec::answer_wait(self.step_budget)
                    .map_err(|reason| PlannerError::Unavailable { name: n.to_string(), reason })?;
                Ok(Box::new(exec::ExecPlanner::new(n, &n[exec::PREFIX.len()..], wait)))
            }
            n if n.starts_with(learned::torchscript::PREFIX) => Ok(Box::new(learned::TorchScriptPlanner::load(
                n,
                PathBuf::from(&n[learned::torchscript::PREFIX.len()..]),
                self.device,
            )?)),
            n => match learned::Method::from_name(n) {
                Some(m) => Ok(Box::new(learned::LearnedPlanner::new(
                    m,
                    self.models.clone(),
                    self.profile.clone(),
                    self.device,
                ))),
                None => Err(PlannerError::Unavailable { name: n.to_string(), reason: "unknown planner".into() }),
            },
        }
    }
}

/// Builds the planner registered as `name`, with the [`Registry::default`] settings.
pub fn create(name: &str) -> Result<Box<dyn Planner>, PlannerError> {
    Registry::default().create(name)
}
