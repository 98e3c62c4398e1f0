//! Training profiles: the sizes and step counts of the learned planners.
//!
//! - `smoke`: seconds; for tests and CI. Tiny network, a handful of scenes.
//! - `cpu` (default): everything fits 2 CPU cores in a few hours; what it changes from the paper
//!   is listed in [`Profile::differences`] and printed into every checkpoint manifest.
//! - `paper`: Urban Driver's network (d = 256, 3 subgraph layers, 8 heads, 1024-wide head) and
//!   long training on all training scenes, for a GPU.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::model::BackboneConfig;
use crate::samples::Perturbation;
use crate::TrainError;

/// The imitation planners this crate trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Open-loop behaviour cloning of 12 future poses with a perturbed ego history.
    BcPerturb,
    /// Urban Driver's closed-loop imitation: unrolled through the step model, back-propagated
    /// through time.
    Bptt,
}

impl Method {
    /// The registry name.
    pub fn name(self) -> &'static str {
        match self {
            Method::BcPerturb => "bc-perturb",
            Method::Bptt => "bptt",
        }
    }

    /// The method of a registry name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "bc-perturb" => Some(Method::BcPerturb),
            "bptt" => Some(Method::Bptt),
            _ => None,
        }
    }

    /// Future poses the network outputs: 12 for BC (the paper's T), 1 per unroll step for BPTT.
    pub fn head_steps(self, horizon: usize) -> i64 {
        match self {
            Method::BcPerturb => horizon as i64,
            Method::Bptt => 1,
        }
    }
}

/// How one planner is trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodSettings {
    /// Optimiser steps.
    pub steps: usize,
    /// Samples per step.
    pub batch: usize,
    /// Adam learning rate at the start; it decays linearly to `lr_end`.
    pub lr: f64,
    /// Learning rate at the last step.
    pub lr_end: f64,
}

/// A training profile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// `smoke`, `cpu` or `paper`.
    pub name: String,
    /// Network sizes (the head's `future_steps` is set per method).
    pub backbone: BackboneConfig,
    /// Training scenes: the first `train_scenes` of the generated `train` split.
    pub train_scenes: usize,
    /// Validation scenes: the next `val_scenes` of the `train` split (never the held-out set).
    pub val_scenes: usize,
    /// Samples of the fixed validation batch.
    pub val_samples: usize,
    /// Future poses (the paper's T = 12).
    pub horizon: usize,
    /// Discount of the BPTT loss over unroll steps (Urban Driver 0.8).
    pub discount: f64,
    /// Perturbation of BC-perturb.
    pub perturbation: Perturbation,
    /// Steps between validation points of the loss curve.
    pub eval_every: usize,
    /// BC-perturb training.
    pub bc: MethodSettings,
    /// BPTT training.
    pub bptt: MethodSettings,
    /// Start BPTT from the BC-perturb checkpoint of the same seed (its backbone, and its head's
    /// first future step) instead of from scratch: closed-loop fine-tuning, so that a short CPU
    /// budget trains a usable BPTT. Urban Driver trains from scratch (`paper` does).
    pub bptt_from_bc: bool,
}

impl Profile {
    /// The profile called `name`.
    pub fn named(name: &str) -> Result<Self, TrainError> {
        let base = |name: &str, backbone, train_scenes, bc, bptt| Profile {
            name: name.into(),
            backbone,
            train_scenes,
            val_scenes: (train_scenes / 20).clamp(1, 50),
            val_samples: 256,
            horizon: 12,
            discount: 0.8,
            perturbation: Perturbation::PAPER,
            eval_every: 100,
            bc,
            bptt,
            bptt_from_bc: false,
        };
        let settings = |steps, batch, lr, lr_end| MethodSettings { steps, batch, lr, lr_end };
        match name {
            "smoke" => {
                let mut p = base(
                    "smoke",
                    BackboneConfig {
                        d_model: 32,
                        subgraph_layers: 1,
                        heads: 2,
                        head_hidden: 64,
                        future_steps: 12,
                        ego_history: true,
                    },
                    4,
                    settings(60, 16, 1e-3, 1e-3),
                    settings(80, 8, 1e-3, 1e-3),
                );
                p.val_samples = 64;
                p.eval_every = 20;
                Ok(p)
            }
            "cpu" => {
                let mut p = base(
                    "cpu",
                    BackboneConfig {
                        d_model: 32,
                        subgraph_layers: 2,
                        heads: 4,
                        head_hidden: 256,
                        future_steps: 12,
                        ego_history: false,
                    },
                    800,
                    settings(3500, 64, 1e-3, 1e-4),
                    settings(150, 32, 1e-4, 1e-5),
                );
                p.bptt_from_bc = true;
                p.eval_every = 100;
                Ok(p)
            }
            "paper" => Ok(base(
                "paper",
                BackboneConfig::paper(12),
                16_000,
                settings(100_000, 64, 1e-3, 1e-4),
                settings(100_000, 32, 1e-3, 1e-4),
            )),
            other => Err(TrainError::Profile(format!("unknown profile `{other}`; known: smoke, cpu, paper"))),
        }
    }

    /// The settings of `method`.
    pub fn settings(&self, method: Method) -> &MethodSettings {
        match method {
            Method::BcPerturb => &self.bc,
            Method::Bptt => &self.bptt,
        }
    }

    /// The network of `method` under this profile.
    pub fn backbone_for(&self, method: Method) -> BackboneConfig {
        BackboneConfig { future_steps: method.head_steps(self.horizon), ..self.backbone }
    }

    /// SHA-256 of what decides the weights of `method`: the profile's sizes, data and settings.
    pub fn config_hash(&self, method: Method) -> String {
        let v = serde_json::json!({
            "method": method,
            "backbone": self.backbone_for(method),
            "train_scenes": self.train_scenes,
            "horizon": self.horizon,
            "discount": self.discount,
            "perturbation": self.perturbation,
            "settings": self.settings(method),
            "from_bc": method == Method::Bptt && self.bptt_from_bc,
            "code": crate::TRAINING_CODE_VERSION,
        });
        let digest = Sha256::digest(v.to_string().as_bytes());
        digest.iter().take(8).map(|b| format!("{b:02x}")).collect()
    }

    /// How this profile differs from the paper's setup, in words (printed into manifests).
    pub fn differences(&self) -> Vec<String> {
        if self.name == "paper" {
            return vec!["none in sizes; generated urban scenes instead of Lyft Level 5".into()];
        }
        vec![
            format!(
                "network d = {}, {} subgraph layers, {} heads, head {} wide (paper: 256, 3, 8, 1024)",
                self.backbone.d_model, self.backbone.subgraph_layers, self.backbone.heads, self.backbone.head_hidden
            ),
            format!("{} training scenes of the generated train split (paper: Lyft's train set)", self.train_scenes),
            format!(
                "BC-perturb {} steps of batch {}, BPTT {} steps of batch {}",
                self.bc.steps, self.bc.batch, self.bptt.steps, self.bptt.batch
            ),
        ]
        .into_iter()
        .chain(
            self.bptt_from_bc.then(|| {
                "BPTT starts from the BC-perturb checkpoint of its seed (Urban Driver: from scratch)".to_string()
            }),
        )
        .collect()
    }
}
