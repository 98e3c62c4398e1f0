//! The networks of the RL planners: a frozen feature extractor (the BC-perturb backbone of the
//! seed), which also gives the reference policy π0; the actor (a squashed diagonal Gaussian); the
//! critics (twin Q for the SAC family, a state value for PPO).

use harness::kinematics::KinematicLimits;
use scenarios::rng::Rng;
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::decode::{bc_execution, decode_open_loop};
use crate::model::{observation_tensors, Backbone};
use crate::observation::{ObsInput, ObservationBatch};

use super::env::NormalisedAction;

/// Bounds of the actor's ln σ.
pub const LOG_STD_BOUNDS: (f64, f64) = (-5.0, 2.0);
/// How far from ±1 π0's mean action is kept, so that its pre-squash mean atanh(a) stays finite.
pub const PRIOR_ACTION_BOUND: f64 = 0.995;
/// Speeds enter the heads divided by this, m/s.
pub const SPEED_SCALE_MPS: f64 = 10.0;

/// One observed state batch, as the heads read it.
pub struct Encoded {
    /// Backbone features with the scaled ego speed appended, `[N, d + 1]`.
    pub features: Tensor,
    /// π0's pre-squash mean, `[N, 2]`: BC-perturb's executed step through the inverse dynamics,
    /// normalised by the kinematic limits.
    pub prior_mean: Tensor,
}

impl Encoded {
    /// Rows `idx` of both tensors.
    pub fn select(&self, idx: &Tensor) -> Encoded {
        Encoded { features: self.features.index_select(0, idx), prior_mean: self.prior_mean.index_select(0, idx) }
    }

    /// The rows of both, one after the other.
    pub fn cat(parts: &[&Encoded]) -> Encoded {
        let f: Vec<&Tensor> = parts.iter().map(|e| &e.features).collect();
        let m: Vec<&Tensor> = parts.iter().map(|e| &e.prior_mean).collect();
        Encoded { features: Tensor::cat(&f, 0), prior_mean: Tensor::cat(&m, 0) }
    }
}

/// The frozen BC-perturb backbone: features for the heads and π0's mean.
pub struct Encoder<'a> {
    /// The network (BC-perturb's, with its trajectory head).
    pub backbone: &'a Backbone,
    /// Limits that scale actions.
    pub limits: KinematicLimits,
    /// The device it runs on.
    pub device: Device,
}

impl Encoder<'_> {
    /// Width of [`Encoded::features`].
    pub fn width(&self) -> i64 {
        self.backbone.config.d_model + 1
    }

    /// Encodes the states `inputs` (time step `dt_s`), without gradients.
    pub fn encode(&self, inputs: &[ObsInput<'_>], dt_s: f64) -> Encoded {
        let obs = ObservationBatch::build(inputs);
        let (p, a, t) = observation_tensors(&obs, self.device);
        let speeds: Vec<f32> = inputs.iter().map(|i| i.speed_mps as f32).collect();
        let v = Tensor::from_slice(&speeds).to_device(self.device).unsqueeze(1);
        tch::no_grad(|| {
            let f = self.backbone.features(&p, &a, &t);
            let plan = bc_execution(&decode_open_loop(&self.backbone.head_output(&f)));
            let first = plan.narrow(1, 0, 1).squeeze_dim(1); // [N, 3]
            let (x, y, yaw) = (first.narrow(1, 0, 1), first.narrow(1, 1, 1), first.narrow(1, 2, 1));
            // The paper's inverse dynamics (harness::kinematics::inverse_dynamics), on tensors.
            let eta = (&x * yaw.cos()).ge(0.0).to_kind(Kind::Float) * 2.0 - 1.0;
            let target_speed = eta * (x.square() + y.square()).sqrt() / dt_s;
            let steer = yaw / dt_s / self.limits.max_yaw_rate_radps;
            let accel = (target_speed - &v) / dt_s / self.limits.max_accel_mps2;
            let prior = Tensor::cat(&[steer, accel], 1).clamp(-PRIOR_ACTION_BOUND, PRIOR_ACTION_BOUND).atanh();
            Encoded { features: Tensor::cat(&[f, v / SPEED_SCALE_MPS], 1), prior_mean: prior }
        })
    }
}

fn mlp(p: &nn::Path<'_>, input: i64, hidden: i64, output: i64, zero_last: bool) -> nn::Sequential {
    let last = if zero_last {
        nn::LinearConfig { ws_init: nn::Init::Const(0.0), bs_init: Some(nn::Init::Const(0.0)), bias: true }
    } else {
        Default::default()
    };
    nn::seq()
        .add(nn::linear(p / 0, input, hidden, Default::default()))
        .add_fn(|x| x.relu())
        .add(nn::linear(p / 1, hidden, hidden, Default::default()))
        .add_fn(|x| x.relu())
        .add(nn::linear(p / 2, hidden, output, last))
}

/// The policy: a diagonal Gaussian over the pre-squash action z, a = tanh(z).
pub struct Actor {
    net: nn::Sequential,
    residual: bool,
    log_std0: f64,
}

impl Actor {
    /// An actor on features of `width`. With `residual`, its mean is π0's plus a learned
    /// correction whose last layer starts at zero, and its ln σ starts at `log_std0`: the policy
    /// begins as π0 itself.
    pub fn new(p: &nn::Path<'_>, width: i64, hidden: i64, residual: bool, log_std0: f64) -> Self {
        Actor { net: mlp(p, width, hidden, 4, residual), residual, log_std0 }
    }

    /// (mean, ln σ) of z, each `[N, 2]`.
    pub fn dist(&self, s: &Encoded) -> (Tensor, Tensor) {
        let out = self.net.forward(&s.features);
        let mut mean = out.narrow(1, 0, 2);
        if self.residual {
            mean += &s.prior_mean;
        }
        let log_std = (out.narrow(1, 2, 2) + self.log_std0).clamp(LOG_STD_BOUNDS.0, LOG_STD_BOUNDS.1);
        (mean, log_std)
    }

    /// The deterministic action tanh(mean), `[N, 2]`.
    pub fn mean_action(&self, s: &Encoded) -> Tensor {
        self.dist(s).0.tanh()
    }
}

/// A standard normal tensor of `shape` from the project's generator (deterministic whatever the
/// thread count).
pub fn normal(rng: &mut Rng, shape: &[i64], device: Device) -> Tensor {
    let n: i64 = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
    Tensor::from_slice(&v).view(shape).to_device(device)
}

/// A reparameterised sample of the squashed Gaussian: (a = tanh(z), z, ln π(a)), with
/// ln π(a) = ln N(z) − Σ ln(1 − a² + 1e−6).
pub fn sample_squashed(mean: &Tensor, log_std: &Tensor, noise: &Tensor) -> (Tensor, Tensor, Tensor) {
    let z = mean + log_std.exp() * noise;
    let a = z.tanh();
    let log_pi = crate::rl_losses::gaussian_log_prob(&z, mean, log_std)
        - (-a.square() + (1.0 + 1e-6)).log().sum_dim_intlist(-1, false, Kind::Float);
    (a, z, log_pi)
}

/// A twin of Q networks on (features, action).
pub struct TwinQ {
    q1: nn::Sequential,
    q2: nn::Sequential,
}

impl TwinQ {
    /// Two Q networks on features of `width` and 2-d actions.
    pub fn new(p: &nn::Path<'_>, width: i64, hidden: i64) -> Self {
        TwinQ { q1: mlp(&(p / "q1"), width + 2, hidden, 1, false), q2: mlp(&(p / "q2"), width + 2, hidden, 1, false) }
    }

    /// (Q1, Q2) of the actions `a` `[N, 2]` in states `s`, each `[N]`.
    pub fn q(&self, s: &Encoded, a: &Tensor) -> (Tensor, Tensor) {
        let x = Tensor::cat(&[&s.features, a], 1);
        (self.q1.forward(&x).squeeze_dim(1), self.q2.forward(&x).squeeze_dim(1))
    }
}

/// A state-value network (PPO's critic).
pub struct Value {
    net: nn::Sequential,
}

impl Value {
    /// A value network on features of `width`.
    pub fn new(p: &nn::Path<'_>, width: i64, hidden: i64) -> Self {
        Value { net: mlp(p, width, hidden, 1, false) }
    }

    /// V(s), `[N]`.
    pub fn v(&self, s: &Encoded) -> Tensor {
        self.net.forward(&s.features).squeeze_dim(1)
    }
}

pub use crate::model::polyak;

/// Actions `[N, 2]` as normalised actions.
pub fn to_actions(a: &Tensor) -> Vec<NormalisedAction> {
    let v: Vec<f32> = Vec::try_from(a.to_device(Device::Cpu).contiguous().view([-1])).expect("float actions");
    v.chunks(2).map(|c| [c[0] as f64, c[1] as f64]).collect()
}
