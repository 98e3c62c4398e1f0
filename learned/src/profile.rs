//! Training profiles: the sizes and step counts of the learned planners.
//!
//! - `smoke`: seconds; for tests and CI. Tiny network, a handful of scenes.
//! - `cpu` (default): everything fits 2 CPU cores in a few hours; what it changes from the paper
//!   is listed in [`Profile::differences`] and printed into every checkpoint manifest.
//! - `paper`: Urban Driver's network (d = 256, 3 subgraph layers, 8 heads, 1024-wide head) and
//!   long training on all training scenes, for a GPU.

use serde::{Deserialize, Serialize};

use crate::model::BackboneConfig;
use crate::samples::Perturbation;
use crate::TrainError;

/// Version of the training code: part of every config hash, so a change that alters training
/// results makes old checkpoints stale. Bump it with such a change.
pub const TRAINING_CODE_VERSION: u32 = 4;

/// Version of the RL training code: part of the RL planners' config hash (with
/// [`TRAINING_CODE_VERSION`]).
pub const RL_CODE_VERSION: u32 = 2;

/// The planners this crate trains: two by imitation, four by reinforcement learning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Open-loop behaviour cloning of 12 future poses with a perturbed ego history.
    BcPerturb,
    /// Urban Driver's closed-loop imitation: unrolled through the step model, back-propagated
    /// through time.
    Bptt,
    /// PPO: on-policy, clipped surrogate, GAE.
    Ppo,
    /// Soft actor-critic with automatic entropy tuning.
    Sac,
    /// SAC with the explicit KL to π0 subtracted from the reward.
    SacExkl,
    /// SAC with the implicit entropy-KL control of the SoftCTRL paper (in the critic target).
    SacImkl,
}

/// Every method, in table order.
pub const METHODS: [Method; 6] =
    [Method::BcPerturb, Method::Bptt, Method::Ppo, Method::Sac, Method::SacExkl, Method::SacImkl];

impl Method {
    /// The registry name.
    pub fn name(self) -> &'static str {
        match self {
            Method::BcPerturb => "bc-perturb",
            Method::Bptt => "bptt",
            Method::Ppo => "ppo",
            Method::Sac => "sac",
            Method::SacExkl => "sac-exkl",
            Method::SacImkl => "sac-imkl",
        }
    }

    /// The method of a registry name.
    pub fn from_name(name: &str) -> Option<Self> {
        METHODS.into_iter().find(|m| m.name() == name)
    }

    /// Whether it is one of the RL planners.
    pub fn is_rl(self) -> bool {
        !matches!(self, Method::BcPerturb | Method::Bptt)
    }

    /// Whether its training starts from the BC-perturb checkpoint of its seed under `profile`
    /// (every RL planner; BPTT where [`Profile::bptt_from_bc`]). Such a checkpoint goes stale
    /// when that BC-perturb is trained again.
    pub fn starts_from_bc(self, profile: &Profile) -> bool {
        self.is_rl() || (self == Method::Bptt && profile.bptt_from_bc)
    }

    /// Future poses the network outputs: 12 for BC (the paper's T), 1 per unroll step for BPTT;
    /// the RL planners read BC-perturb's network.
    pub fn head_steps(self, horizon: usize) -> i64 {
        match self {
            Method::Bptt => 1,
            _ => horizon as i64,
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

/// How the RL planners are trained (DriverGym-style episodes on the harness's simulator).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RlConfig {
    /// Episodes stepped together.
    pub envs: usize,
    /// Steps per episode (DriverGym's 32).
    pub episode_steps: usize,
    /// Discount γ (the paper's 0.8).
    pub gamma: f64,
    /// Width of the two hidden layers of actor and critic heads.
    pub hidden: i64,
    /// ln σ0 of π0 on both action axes (the paper's −1.5).
    pub log_std0: f64,
    /// The actor's mean is π0's plus a learned correction that starts at zero (and its ln σ
    /// starts at ln σ0), so that training starts from BC-perturb's behaviour; otherwise the
    /// actor head starts from random weights on the BC backbone, as in the paper.
    pub residual_actor: bool,
    /// Replay buffer capacity, transitions.
    pub buffer: usize,
    /// Transitions collected before the first update.
    pub learning_starts: usize,
    /// Transitions sampled for training per transition collected (RLlib's training intensity).
    pub training_intensity: usize,
    /// Samples per SAC update.
    pub batch: usize,
    /// Target-network averaging ρ: t ← ρ·t + (1 − ρ)·online (the paper's 0.995).
    pub polyak: f64,
    /// Target entropy of automatic entropy tuning (−|A| = −2).
    pub target_entropy: f64,
    /// Initial entropy temperature of SAC and SAC-ExKL.
    pub initial_temperature: f64,
    /// SAC-ExKL's weight α of KL(π ‖ π0) in the reward (the paper's 0.3).
    pub exkl_alpha: f64,
    /// SAC-ImKL's total temperature τ (the paper's 1.2).
    pub imkl_tau: f64,
    /// SAC-ImKL's KL share α (the paper's 0.4): w_KL = α·τ, w_H = (1 − α)·τ.
    pub imkl_alpha: f64,
    /// Lower bound l0 of ln π0 in SAC-ImKL's target, bounded to [l0, 0] as Munchausen RL and the
    /// authors' code do; `None` for the paper's formula as written.
    pub imkl_log_pi0_clip: Option<f64>,
    /// PPO: passes over each rollout.
    pub ppo_epochs: usize,
    /// PPO: samples per minibatch.
    pub ppo_minibatch: usize,
    /// PPO: clip ε of the ratio.
    pub ppo_clip: f64,
    /// PPO: GAE's λ.
    pub gae_lambda: f64,
    /// PPO: weight of the value loss.
    pub value_weight: f64,
    /// Environment steps between closed-loop validation points of the training curve.
    pub eval_every: usize,
    /// Validation scenes (the profile's, training distribution) simulated whole at each point.
    /// The saved actor is the one of the point with the fewest failures.
    pub eval_scenes: usize,
    /// Share of training episodes that start off the log: the ego's pose and speed moved by a
    /// draw of the profile's perturbation (every offset, whatever its probability), so RL also
    /// learns in the drifted states where whole-scene failures happen (0: all start on the log).
    #[serde(default)]
    pub off_log_starts: f64,
    /// Whether the training episodes' other agents react (`harness::agents`, `bench train
    /// --agents reactive`, the profile override `+agents=reactive`) instead of replaying their
    /// log. Recorded in the checkpoint manifest (and config hash) only where set.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub reactive_agents: bool,
    /// PPO's training (steps = environment transitions).
    pub ppo: MethodSettings,
    /// SAC's.
    pub sac: MethodSettings,
    /// SAC-ExKL's.
    pub sac_exkl: MethodSettings,
    /// SAC-ImKL's.
    pub sac_imkl: MethodSettings,
}

impl RlConfig {
    /// The paper's hyper-parameters, with `steps` transitions for the KL variants, 1.5× for SAC
    /// and 30× for PPO, and learning rate `lr` decaying linearly to lr/10.
    fn with_steps(kl_steps: usize, lr: f64) -> Self {
        let s = |steps| MethodSettings { steps, batch: 256, lr, lr_end: lr / 10.0 };
        RlConfig {
            envs: 16,
            episode_steps: 32,
            gamma: 0.8,
            hidden: 256,
            log_std0: -1.5,
            residual_actor: false,
            buffer: 100_000,
            learning_starts: 1024,
            training_intensity: 32,
            batch: 256,
            polyak: 0.995,
            target_entropy: -2.0,
            initial_temperature: 1.0,
            exkl_alpha: 0.3,
            imkl_tau: 1.2,
            imkl_alpha: 0.4,
            imkl_log_pi0_clip: None,
            ppo_epochs: 4,
            ppo_minibatch: 256,
            ppo_clip: 0.1,
            gae_lambda: 0.95,
            value_weight: 0.5,
            eval_every: kl_steps / 8,
            eval_scenes: 10,
            off_log_starts: 0.0,
            reactive_agents: false,
            ppo: s(kl_steps * 30),
            sac: s(kl_steps * 3 / 2),
            sac_exkl: s(kl_steps),
            sac_imkl: s(kl_steps),
        }
    }

    /// The `cpu` profile's: the paper's settings but for the lengths and learning rate (see
    /// [`Profile::differences`]).
    pub fn cpu() -> Self {
        let mut c = RlConfig::with_steps(60_000, 3e-4);
        c.residual_actor = true;
        c.off_log_starts = 0.5;
        c.eval_scenes = 40;
        c.ppo.steps = 300_000;
        c.eval_every = 10_000;
        c
    }
}

impl Default for RlConfig {
    /// The `cpu` profile's (for manifests written before the RL planners existed).
    fn default() -> Self {
        RlConfig::cpu()
    }
}

/// The base of a profile name: `cpu` for `cpu+w_kl=0.3` (the part before the first override).
pub fn base_name(name: &str) -> &str {
    name.split('+').next().unwrap_or(name)
}

/// The override that trains without the route ([`Profile::route`]).
pub const ROUTE_OFF: &str = "route=off";

/// The override whose RL episodes have reactive agents ([`RlConfig::reactive_agents`]); the
/// imitation checkpoints are the base profile's (imitation learns from the log alone).
pub const AGENTS_REACTIVE: &str = "agents=reactive";

/// The name the imitation checkpoints of profile `name` are kept under: its base, with
/// `+route=off` where it hides the route (the RL coefficients do not touch imitation weights;
/// the route does). `cpu+w_kl=0.3` → `cpu`; `cpu+route=off+kl=0.1` → `cpu+route=off`.
pub fn imitation_name(name: &str) -> String {
    let base = base_name(name);
    if name.split('+').skip(1).any(|kv| kv == ROUTE_OFF) {
        format!("{base}+{ROUTE_OFF}")
    } else {
        base.to_string()
    }
}

/// `name` with the override `kv` added, unless it has it already: `cpu` and `agents=reactive`
/// give `cpu+agents=reactive` (`bench train --agents reactive`).
pub fn with_override(name: &str, kv: &str) -> String {
    if name.split('+').skip(1).any(|o| o == kv) {
        name.to_string()
    } else {
        format!("{name}+{kv}")
    }
}

/// One point of a coefficient sweep: the overrides it sets, in the order of its axes.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepPoint {
    /// (key, value) of each override: `w_entropy`, `w_kl` or `kl`.
    pub params: Vec<(&'static str, f64)>,
}

impl SweepPoint {
    /// `w_entropy=0.7,w_kl=0.3`: the point's folder under `points/`.
    pub fn label(&self) -> String {
        self.params.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(",")
    }

    /// The profile it trains and runs: `cpu+w_entropy=0.7+w_kl=0.3` (read back by
    /// [`Profile::named`]).
    pub fn profile(&self, base: &str) -> String {
        self.params.iter().fold(base.to_string(), |name, (k, v)| format!("{name}+{k}={v}"))
    }
}

/// The grid of `bench sweep`: every combination of the given values of the planner's
/// coefficients (SAC-ImKL: `w_entropy`, `w_kl`; SAC-ExKL: `kl`; an axis left empty keeps the
/// profile's), and the coefficient plotted on the x axis.
pub fn sweep_grid(
    planner: Method,
    w_kl: &[f64],
    w_entropy: &[f64],
    kl: &[f64],
) -> Result<(Vec<SweepPoint>, &'static str), TrainError> {
    let bad = |why: &str| Err(TrainError::Profile(why.to_string()));
    let (axes, x): (Vec<(&'static str, &[f64])>, &'static str) = match planner {
        Method::SacImkl => {
            if !kl.is_empty() {
                return bad("--kl is SAC-ExKL's; sac-imkl sweeps --w-kl and --w-entropy");
            }
            let x = if w_kl.len() > 1 || w_entropy.len() <= 1 { "w_kl" } else { "w_entropy" };
            (vec![("w_entropy", w_entropy), ("w_kl", w_kl)], x)
        }
        Method::SacExkl => {
            if !w_kl.is_empty() || !w_entropy.is_empty() {
                return bad("--w-kl and --w-entropy are SAC-ImKL's; sac-exkl sweeps --kl");
            }
            (vec![("kl", kl)], "kl")
        }
        other => return bad(&format!("--planner {}: `bench sweep` sweeps sac-imkl or sac-exkl", other.name())),
    };
    let mut points = vec![SweepPoint { params: vec![] }];
    for (key, values) in axes.iter().filter(|(_, v)| !v.is_empty()) {
        points = points
            .into_iter()
            .flat_map(|p| {
                values.iter().map(move |v| SweepPoint { params: [p.params.clone(), vec![(*key, *v)]].concat() })
            })
            .collect();
    }
    if points.iter().all(|p| p.params.is_empty()) {
        return bad("no values to sweep: give e.g. --w-kl 0,0.1,0.3 (sac-imkl) or --kl 0,0.3,1 (sac-exkl)");
    }
    Ok((points, x))
}

fn route_shown() -> bool {
    true
}

/// Training scenes resident at once unless a profile says otherwise.
pub const RESIDENT_SCENES: usize = 1_000;

fn default_resident_scenes() -> usize {
    RESIDENT_SCENES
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
    /// Training scenes held in memory at once: more are streamed in windows of this many
    /// ([`crate::data`]); about 1 GB per 1,000 generated scenes.
    #[serde(default = "default_resident_scenes")]
    pub resident_scenes: usize,
    /// Samples of the fixed validation batch.
    pub val_samples: usize,
    /// Future poses (the paper's T = 12).
    pub horizon: usize,
    /// Discount of the BPTT loss over unroll steps (Urban Driver 0.8).
    pub discount: f64,
    /// Perturbation of BC-perturb.
    pub perturbation: Perturbation,
    /// Share of BC-perturb's training samples whose ego history is hidden (ChauffeurNet's
    /// past-motion dropout), so the network cannot rely on copying its own speed.
    #[serde(default)]
    pub history_dropout: f64,
    /// Decay of the exponential moving average of the imitation networks' weights that
    /// closed-loop validation drives and the checkpoint keeps (0: the raw weights).
    #[serde(default)]
    pub weight_ema: f64,
    /// Whether BC-perturb and BPTT leave out the logged frames where the ego waits with nothing
    /// in view to wait for ([`crate::samples::unexplained_wait`]): at rest, the way ahead clear,
    /// no movement of its route given way to, its lane not held by a light (paper: every frame).
    #[serde(default)]
    pub curate_waits: bool,
    /// Steps between validation points of the loss curve.
    pub eval_every: usize,
    /// Closed-loop validation of BC-perturb and BPTT: at step 0 and about this many more points
    /// of training (every `steps / closed_loop_points` steps, rounded down to a multiple of
    /// `eval_every`, and the last step), the network drives the validation scenes whole, and the
    /// weights with the fewest failures are the ones kept. 0: no closed-loop validation, the
    /// last weights are kept.
    #[serde(default)]
    pub closed_loop_points: usize,
    /// Whether training shows the route and goal (samples, closed-loop validation, RL episodes),
    /// as `bench run` does by default; `false` in a `+route=off` profile, whose checkpoints are
    /// the ones for `bench run --route off` (the paper's input, without a route).
    #[serde(default = "route_shown")]
    pub route: bool,
    /// BC-perturb training.
    pub bc: MethodSettings,
    /// BPTT training.
    pub bptt: MethodSettings,
    /// Start BPTT from the BC-perturb checkpoint of the same seed (its backbone, and its head's
    /// first future step) instead of from scratch: closed-loop fine-tuning, so that a short CPU
    /// budget trains a usable BPTT. Urban Driver trains from scratch (`paper` does).
    pub bptt_from_bc: bool,
    /// The RL planners.
    #[serde(default)]
    pub rl: RlConfig,
}

impl Profile {
    /// The profile called `name`: `smoke`, `cpu` or `paper`, optionally followed by overrides,
    /// each `+key=value`: the RL coefficients (the points of `bench sweep`): `w_entropy` and
    /// `w_kl` (SAC-ImKL's w_H and w_KL; the other keeps the base's), `kl` (SAC-ExKL's α), e.g.
    /// `cpu+w_entropy=0.7+w_kl=0.3`; and `route=off`, training without the route and goal (for
    /// `bench run --route off`). Imitation checkpoints are shared with the base profile, or its
    /// `+route=off` variant ([`imitation_name`]): the RL coefficients do not touch them.
    pub fn named(name: &str) -> Result<Self, TrainError> {
        let Some((base, overrides)) = name.split_once('+') else { return Self::base_named(name) };
        let mut p = Self::base_named(base)?;
        let (mut w_entropy, mut w_kl) = ((1.0 - p.rl.imkl_alpha) * p.rl.imkl_tau, p.rl.imkl_alpha * p.rl.imkl_tau);
        for kv in overrides.split('+') {
            if kv == ROUTE_OFF {
                p.route = false;
                continue;
            }
            if kv == AGENTS_REACTIVE {
                p.rl.reactive_agents = true;
                continue;
            }
            let bad = || {
                TrainError::Profile(format!(
                    "profile `{name}`: `{kv}` is not KEY=NUMBER (keys: w_entropy, w_kl, kl), {ROUTE_OFF} or {AGENTS_REACTIVE}"
                ))
            };
            let (key, value) = kv.split_once('=').ok_or_else(bad)?;
            let value: f64 = value.parse().map_err(|_| bad())?;
            if !(value.is_finite() && value >= 0.0) {
                return Err(TrainError::Profile(format!("profile `{name}`: {key} must be a number ≥ 0")));
            }
            match key {
                "w_entropy" => w_entropy = value,
                "w_kl" => w_kl = value,
                "kl" => p.rl.exkl_alpha = value,
                _ => return Err(bad()),
            }
        }
        p.rl.imkl_tau = w_entropy + w_kl;
        p.rl.imkl_alpha = if p.rl.imkl_tau > 0.0 { w_kl / p.rl.imkl_tau } else { 0.0 };
        p.name = name.to_string();
        Ok(p)
    }

    /// The base profile's name: `name` up to its first `+` override.
    pub fn base_name(&self) -> &str {
        base_name(&self.name)
    }

    /// The name its imitation checkpoints are kept under ([`imitation_name`]).
    pub fn imitation_name(&self) -> String {
        imitation_name(&self.name)
    }

    fn base_named(name: &str) -> Result<Self, TrainError> {
        let base = |name: &str, backbone, train_scenes, bc, bptt| Profile {
            name: name.into(),
            backbone,
            train_scenes,
            val_scenes: (train_scenes / 20).clamp(1, 50),
            resident_scenes: RESIDENT_SCENES,
            val_samples: 256,
            horizon: 12,
            discount: 0.8,
            perturbation: Perturbation::PAPER,
            history_dropout: 0.0,
            weight_ema: 0.0,
            curate_waits: false,
            eval_every: 100,
            closed_loop_points: 0,
            route: true,
            bc,
            bptt,
            bptt_from_bc: false,
            rl: RlConfig::cpu(),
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
                    settings(120, 8, 2e-4, 2e-5),
                );
                p.val_samples = 64;
                p.eval_every = 20;
                let rl = &mut p.rl;
                rl.envs = 4;
                rl.episode_steps = 8;
                rl.hidden = 32;
                rl.buffer = 2_000;
                rl.learning_starts = 64;
                rl.batch = 32;
                rl.ppo_minibatch = 32;
                rl.eval_every = 150;
                rl.eval_scenes = 1;
                for (m, steps) in
                    [(&mut rl.ppo, 512), (&mut rl.sac, 300), (&mut rl.sac_exkl, 300), (&mut rl.sac_imkl, 300)]
                {
                    *m = MethodSettings { steps, batch: 32, lr: 1e-3, lr_end: 1e-3 };
                }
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
                    settings(10_000, 64, 1e-3, 1e-4),
                    settings(150, 32, 1e-4, 1e-5),
                );
                p.bptt_from_bc = true;
                p.eval_every = 100;
                p.closed_loop_points = 7;
                p.perturbation.speed_std_mps = 1.0;
                p.perturbation.slow_share = 0.25;
                p.weight_ema = 0.999;
                p.curate_waits = true;
                Ok(p)
            }
            "paper" => {
                let mut p = base(
                    "paper",
                    BackboneConfig::paper(12),
                    16_000,
                    settings(100_000, 64, 1e-3, 1e-4),
                    settings(100_000, 32, 1e-3, 1e-4),
                );
                p.rl = RlConfig::with_steps(200_000, 3e-5);
                p.rl.ppo.steps = 6_000_000;
                p.rl.sac.steps = 300_000;
                p.rl.eval_every = 10_000;
                Ok(p)
            }
            other => Err(TrainError::Profile(format!("unknown profile `{other}`; known: smoke, cpu, paper"))),
        }
    }

    /// The settings of `method`.
    pub fn settings(&self, method: Method) -> &MethodSettings {
        match method {
            Method::BcPerturb => &self.bc,
            Method::Bptt => &self.bptt,
            Method::Ppo => &self.rl.ppo,
            Method::Sac => &self.rl.sac,
            Method::SacExkl => &self.rl.sac_exkl,
            Method::SacImkl => &self.rl.sac_imkl,
        }
    }

    /// The network of `method` under this profile.
    pub fn backbone_for(&self, method: Method) -> BackboneConfig {
        BackboneConfig { future_steps: method.head_steps(self.horizon), ..self.backbone }
    }

    /// SHA-256 of what decides the weights of `method`: the profile's sizes, data and settings.
    pub fn config_hash(&self, method: Method) -> String {
        let mut v = serde_json::json!({
            "method": method,
            "backbone": self.backbone_for(method),
            "train_scenes": self.train_scenes,
            "horizon": self.horizon,
            "discount": self.discount,
            "perturbation": self.perturbation,
            "history_dropout": self.history_dropout,
            "settings": self.settings(method),
            "from_bc": method == Method::Bptt && self.bptt_from_bc,
            "closed_loop_points": if method.is_rl() { 0 } else { self.closed_loop_points },
            "code": TRAINING_CODE_VERSION,
        });
        if self.weight_ema > 0.0 && !method.is_rl() {
            v["weight_ema"] = self.weight_ema.into();
        }
        if self.curate_waits && !method.is_rl() {
            v["curate_waits"] = true.into();
        }
        if !self.route {
            v["route"] = false.into();
        }
        if self.train_scenes > self.resident_scenes {
            // Streamed in windows: the window decides which scenes each step draws from.
            v["resident_scenes"] = self.resident_scenes.into();
        }
        if method.is_rl() {
            v["rl"] = serde_json::to_value(&self.rl).expect("RL settings serialise");
            v["rl_code"] = RL_CODE_VERSION.into();
        }
        scenarios::digest::sha256_hex(v.to_string().as_bytes())[..16].to_string()
    }

    /// How this profile differs from the paper's setup, in words (printed into manifests).
    pub fn differences(&self) -> Vec<String> {
        let input = if self.route {
            "the input also carries stop and yield control (lane types 11, 12), lane speed limits and the route's lanes (types + 8, chosen first; 21 where its junction movement is blocked now by a pedestrian on a crosswalk it crosses or a vehicle on a conflicting lane); the paper's carries none of them"
        } else {
            "the input also carries stop and yield control (lane types 11, 12) and lane speed limits, but not the route (route=off); the paper's carries none of them"
        };
        let common = [
            input.to_string(),
            "BC-perturb's recovery targets close the along-track gap to the log (at most 3 m/s² more than the log's acceleration) and steer toward the logged path at least 4 m ahead (l5kit: a least-squares Ackermann fit)".to_string(),
        ];
        if self.base_name() == "paper" {
            return [
                "none in sizes; generated urban scenes instead of Lyft Level 5".into(),
                "RL planners: the BC-perturb backbone is frozen and shared by actor and critics (paper: SAC's actor and critics fine-tune their own copies)".into(),
            ]
            .into_iter()
            .chain(common)
            .collect();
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
        .chain([
            format!(
                "RL planners: {} environment steps for SAC-ExKL and SAC-ImKL, {} for SAC, {} for PPO (paper: 200K, 200K, 300K, 6M)",
                self.rl.sac_exkl.steps, self.rl.sac.steps, self.rl.ppo.steps
            ),
            format!(
                "RL planners: learning rate {:.0e} -> {:.0e} linear (paper: 3e-5 -> 3e-6)",
                self.rl.sac.lr, self.rl.sac.lr_end
            ),
            "RL planners: the BC-perturb backbone of the seed is frozen and its features are shared by actor and critics (paper: SAC's actor and critics fine-tune their own copies)".into(),
        ])
        .chain(self.rl.residual_actor.then(|| {
            "RL planners: the actor's mean is π0's plus a learned correction starting at zero, so training starts from BC-perturb's behaviour (paper: a fresh actor head)".to_string()
        }))
        .chain(self.rl.reactive_agents.then(|| {
            "RL planners: the training episodes' vehicles react to the ego (IDM along their logged paths, agents=reactive) (paper: log replay)".to_string()
        }))
        .chain((self.rl.off_log_starts > 0.0).then(|| {
            format!(
                "RL planners: {:.0} % of training episodes start off the log, moved by a draw of the perturbation (paper: all on the log)",
                100.0 * self.rl.off_log_starts
            )
        }))
        .chain((self.perturbation.speed_std_mps > 0.0).then(|| {
            format!(
                "BC-perturb's perturbation also offsets the speed (std {} m/s), {} (l5kit: pose only)",
                self.perturbation.speed_std_mps,
                if self.backbone.ego_history {
                    "which the ego history shows"
                } else {
                    "where its target starts (its network, without ego history, does not see it; RL's off-log starts do)"
                }
            )
        }))
        .chain((self.perturbation.slow_share > 0.0).then(|| {
            format!(
                "BC-perturb slows {:.0} % of its perturbed samples to 20-90 % of the log's speed, the target recovering it (l5kit: none)",
                100.0 * self.perturbation.slow_share
            )
        }))
        .chain((!self.backbone.ego_history).then(|| {
            "BC-perturb's and BPTT's network sees the ego now, not one frame ago, so it cannot copy its own speed (Urban Driver: one frame of ego history); the RL heads get the speed".to_string()
        }))
        .chain((self.history_dropout > 0.0).then(|| {
            format!(
                "BC-perturb hides the ego history in {:.0} % of its samples (ChauffeurNet's past-motion dropout; Urban Driver: none)",
                100.0 * self.history_dropout
            )
        }))
        .chain((self.weight_ema > 0.0).then(|| {
            format!(
                "BC-perturb and BPTT validate and keep an exponential moving average of their weights (decay {}; paper: the raw weights)",
                self.weight_ema
            )
        }))
        .chain(self.curate_waits.then(|| {
            "BC-perturb and BPTT leave out the frames where the logged ego waits at rest with the way ahead clear, no junction movement of its route given way to (a pedestrian on a crosswalk it crosses, a vehicle on a conflicting lane) and no light holding its lane (paper: every frame)".to_string()
        }))
        .chain((self.closed_loop_points > 0).then(|| {
            format!(
                "BC-perturb and BPTT keep the weights of the closed-loop validation point (of {} over training, {} validation scenes of the train split) with the fewest failures (paper: the last weights)",
                self.closed_loop_points + 1,
                self.val_scenes
            )
        }))
        .chain(common)
        .collect()
    }
}

/// The learning rate at `step` of `steps`: linear from `lr` to `lr_end`.
pub fn lr_at(step: usize, steps: usize, lr: f64, lr_end: f64) -> f64 {
    if steps <= 1 {
        return lr;
    }
    lr + (lr_end - lr) * step as f64 / (steps - 1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sweep_grid_is_every_combination_and_its_profiles_read_back() {
        let (points, x) = sweep_grid(Method::SacImkl, &[0.0, 0.3], &[0.7], &[]).unwrap();
        assert_eq!(x, "w_kl");
        let labels: Vec<String> = points.iter().map(SweepPoint::label).collect();
        assert_eq!(labels, ["w_entropy=0.7,w_kl=0", "w_entropy=0.7,w_kl=0.3"]);
        let p = Profile::named(&points[1].profile("cpu")).unwrap();
        assert!((p.rl.imkl_tau - 1.0).abs() < 1e-12 && (p.rl.imkl_alpha - 0.3).abs() < 1e-12);
        assert!(sweep_grid(Method::SacImkl, &[], &[], &[0.1]).is_err());
        assert!(sweep_grid(Method::SacExkl, &[], &[], &[]).is_err());
        assert!(sweep_grid(Method::Ppo, &[], &[], &[0.1]).is_err());
        assert_eq!(with_override("cpu", AGENTS_REACTIVE), "cpu+agents=reactive");
        assert_eq!(with_override("cpu+agents=reactive", AGENTS_REACTIVE), "cpu+agents=reactive");
    }

    #[test]
    fn overrides_set_the_rl_coefficients_and_only_the_rl_hashes() {
        let base = Profile::named("cpu").unwrap();
        let p = Profile::named("cpu+w_entropy=0.7+w_kl=0.3").unwrap();
        assert_eq!(p.name, "cpu+w_entropy=0.7+w_kl=0.3");
        assert_eq!(p.base_name(), "cpu");
        assert!((p.rl.imkl_tau - 1.0).abs() < 1e-12 && (p.rl.imkl_alpha - 0.3).abs() < 1e-12);
        // One weight alone keeps the base's other weight (w_H = 0.6·1.2 = 0.72).
        let q = Profile::named("cpu+w_kl=0").unwrap();
        assert!((q.rl.imkl_tau - 0.72).abs() < 1e-12 && q.rl.imkl_alpha == 0.0);
        assert_eq!(Profile::named("cpu+kl=1").unwrap().rl.exkl_alpha, 1.0);
        for m in [Method::BcPerturb, Method::Bptt] {
            assert_eq!(p.config_hash(m), base.config_hash(m), "{}", m.name());
        }
        assert_ne!(p.config_hash(Method::SacImkl), base.config_hash(Method::SacImkl));
        for bad in ["cpu+w_kl", "cpu+w_kl=x", "cpu+tau=1", "cpu+kl=-1", "gpu+kl=1"] {
            assert!(Profile::named(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_route_off_profile_trains_its_own_imitation_checkpoints() {
        let base = Profile::named("cpu").unwrap();
        let off = Profile::named("cpu+route=off").unwrap();
        assert!(base.route && !off.route);
        assert_eq!((off.imitation_name(), base.imitation_name()), ("cpu+route=off".into(), "cpu".into()));
        assert_eq!(imitation_name("cpu+w_kl=0.3+route=off"), "cpu+route=off");
        assert_eq!(imitation_name("cpu+w_kl=0.3"), "cpu");
        for m in crate::METHODS {
            assert_ne!(off.config_hash(m), base.config_hash(m), "{}", m.name());
        }
        // The RL coefficients still leave the imitation weights alone.
        let both = Profile::named("cpu+route=off+kl=0.1").unwrap();
        assert_eq!(both.config_hash(Method::BcPerturb), off.config_hash(Method::BcPerturb));
        assert!(off.differences().iter().any(|d| d.contains("not the route")));
        let (a, _) = crate::checkpoint::paths(std::path::Path::new("m"), "bc-perturb", "cpu+route=off+kl=0.1", 0);
        let (b, _) = crate::checkpoint::paths(std::path::Path::new("m"), "bc-perturb", "cpu", 0);
        assert_ne!(a, b);
        assert!(Profile::named("cpu+route=maybe").is_err());
    }

    #[test]
    fn the_paper_profile_has_the_papers_rl_settings() {
        let p = Profile::named("paper").unwrap().rl;
        assert_eq!(
            (p.sac_exkl.steps, p.sac_imkl.steps, p.sac.steps, p.ppo.steps),
            (200_000, 200_000, 300_000, 6_000_000)
        );
        assert_eq!((p.gamma, p.batch, p.buffer, p.polyak), (0.8, 256, 100_000, 0.995));
        assert_eq!((p.sac.lr, p.sac.lr_end), (3e-5, 3e-6));
        assert_eq!((p.exkl_alpha, p.imkl_tau, p.imkl_alpha, p.log_std0), (0.3, 1.2, 0.4, -1.5));
        assert!(!p.residual_actor);
        for m in crate::METHODS {
            assert_eq!(Method::from_name(m.name()), Some(m));
        }
    }
}
