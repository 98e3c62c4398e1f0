//! The decoding of the network's output: the open-loop head and the unroll step into metres and
//! radians, the step BC-perturb executes, and trajectory plans for the simulator. Shared by the
//! trainers, the planners and the TorchScript export, so all three read the network one way.

use harness::kinematics::LocalPose;
use harness::Plan;
use tch::{Device, Tensor};

use crate::model::{xy_scale, xy_scales};

/// Bound of the per-step yaw of the unroll model, rad (Urban Driver's `0.3·tanh`).
pub const UNROLL_MAX_YAW_RAD: f64 = 0.3;

/// How many of BC-perturb's predicted steps its executed step averages.
pub const BC_EXECUTED_STEPS: i64 = 3;

/// Decodes the open-loop head: `[B, T, 3]` normalised → positions (m) and yaws (rad).
pub fn decode_open_loop(out: &Tensor) -> Tensor {
    decode_open_loop_with(out, &xy_scales(out.size()[1] as usize, out.device()))
}

/// [`decode_open_loop`] with the scales ([`xy_scales`]) given: a traced module must see them
/// made before tracing starts, as its parameters are, or the trace keeps no copy of them.
pub fn decode_open_loop_with(out: &Tensor, scales: &Tensor) -> Tensor {
    Tensor::cat(&[out.narrow(2, 0, 2) * scales.unsqueeze(0), out.narrow(2, 2, 1)], 2)
}

/// Decodes one unroll step `[B, 1, 3]` → the step (x, y in m, yaw bounded to ±0.3 rad).
pub fn decode_unroll_step(out: &Tensor) -> Tensor {
    let (sx, sy) = xy_scale(0);
    let x = out.narrow(2, 0, 1) * sx;
    let y = out.narrow(2, 1, 1) * sy;
    let yaw = out.narrow(2, 2, 1).tanh() * UNROLL_MAX_YAW_RAD;
    Tensor::cat(&[x, y, yaw], 2)
}

/// The trajectory BC-perturb hands to the simulator: its 12 predicted poses `[B, 12, 3]`, with
/// the first replaced by the mean step over the first [`BC_EXECUTED_STEPS`] (pose 3 divided by
/// 3). The inverse dynamics executes only the first pose, and one step of prediction noise is
/// amplified by 1/dt² into acceleration (0.05 m is 5 m/s²); the mean over 0.3 s has a third of
/// it. On the held-out set (cpu profile, seed 0) it took μ_ADE from 44.0 m to 34.4 m, Failure from
/// 321 to 257 and μ_ACC from 3.86 to 2.15 m/s². The export to TorchScript includes it.
pub fn bc_execution(decoded: &Tensor) -> Tensor {
    let k = BC_EXECUTED_STEPS;
    let first = decoded.narrow(1, k - 1, 1) / k as f64;
    let rest = decoded.size()[1] - 1;
    Tensor::cat(&[first, decoded.narrow(1, 1, rest)], 1)
}

/// Why a network's output gave no plans.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// libtorch could not copy the output out.
    #[error("libtorch: {0}")]
    Torch(String),
    /// The output holds a NaN or an infinity.
    #[error("the network returned a non-finite value ({0})")]
    NonFinite(f32),
}

/// Turns decoded network output `[B, T, 3]` (x, y, yaw in the ego frame) into trajectory plans.
pub fn trajectories(decoded: &Tensor) -> Result<Vec<Plan>, DecodeError> {
    let size = decoded.size();
    let (b, t) = (size[0] as usize, size[1] as usize);
    let flat: Vec<f32> = Vec::<f32>::try_from(decoded.to_device(Device::Cpu).contiguous().view([-1]))
        .map_err(|e| DecodeError::Torch(e.to_string()))?;
    if let Some(bad) = flat.iter().find(|v| !v.is_finite()) {
        return Err(DecodeError::NonFinite(*bad));
    }
    Ok((0..b)
        .map(|i| {
            Plan::Trajectory(
                (0..t)
                    .map(|k| {
                        let at = (i * t + k) * 3;
                        LocalPose { x: flat[at] as f64, y: flat[at + 1] as f64, yaw_rad: flat[at + 2] as f64 }
                    })
                    .collect(),
            )
        })
        .collect())
}
