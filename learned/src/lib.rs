//! # learned — the learned planners of bench
//!
//! Urban Driver's vectorized observation ([`observation`]) and backbone ([`model`]), the
//! imitation planners of the SoftCTRL paper trained by this crate — BC-perturb (open loop, with a
//! perturbed ego history) and BPTT (closed loop through the unrolled step model) — their training
//! profiles ([`profile`]), loops ([`train`]) and checkpoints ([`checkpoint`]), the closed-loop
//! planner over a checkpoint ([`planner`]) and TorchScript modules as planners ([`torchscript`]).
//! Everything runs on CPU through tch (libtorch); `Device::Cuda` where libtorch sees a GPU.

pub mod checkpoint;
pub mod data;
pub mod decode;
pub mod jobs;
pub mod model;
pub mod observation;
pub mod perf;
pub mod planner;
pub mod profile;
pub mod rl;
pub mod rl_losses;
pub mod samples;
pub mod torchscript;
pub mod train;
pub mod validation;

pub use planner::LearnedPlanner;
pub use profile::{Method, Profile, METHODS};
pub use tch;
pub use torchscript::TorchScriptPlanner;

use std::path::{Path, PathBuf};

pub use profile::{RL_CODE_VERSION, TRAINING_CODE_VERSION};

/// Errors of training and checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint is missing, damaged or does not match.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An unknown profile.
    #[error("{0}")]
    Profile(String),
    /// The training data cannot be used.
    #[error("training data: {0}")]
    Data(String),
    /// libtorch reported an error.
    #[error("libtorch: {0}")]
    Torch(String),
    /// The loss became non-finite.
    #[error("training diverged at step {step}: loss {loss}")]
    Diverged {
        /// The step.
        step: usize,
        /// The loss.
        loss: f64,
    },
}

impl TrainError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        TrainError::Io { path: path.to_path_buf(), source }
    }
}

/// A `--device` libtorch cannot use.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DeviceError {
    /// `cuda`, but libtorch sees no GPU.
    #[error("--device cuda: libtorch sees no GPU (install the full torch wheel with CUDA, and set LIBTORCH)")]
    NoGpu,
    /// `cuda:N` for a GPU libtorch does not see.
    #[error("--device {0}: no such GPU visible to libtorch")]
    NoSuchGpu(String),
    /// Neither `cpu`, `cuda` nor `cuda:N`.
    #[error("--device {0}: expected cpu, cuda or cuda:N")]
    Unknown(String),
}

/// Parses a `--device` value: `cpu`, `cuda` or `cuda:N`.
pub fn parse_device(s: &str) -> Result<tch::Device, DeviceError> {
    match s {
        "cpu" => Ok(tch::Device::Cpu),
        "cuda" if tch::Cuda::is_available() => Ok(tch::Device::Cuda(0)),
        "cuda" => Err(DeviceError::NoGpu),
        s => match s.strip_prefix("cuda:").and_then(|n| n.parse::<usize>().ok()) {
            Some(n) if tch::Cuda::is_available() && (n as i64) < tch::Cuda::device_count() => Ok(tch::Device::Cuda(n)),
            Some(_) => Err(DeviceError::NoSuchGpu(s.into())),
            None => Err(DeviceError::Unknown(s.into())),
        },
    }
}

/// Sets libtorch's intra-op pool to `threads` (`None`: every core) and its inter-op pool to 1. The planners and the
/// training run one graph at a time, so inter-op threads would only compete with the intra-op
/// ones; left alone, OpenMP picks its own count whatever `--threads` says. Call once, before the
/// first tensor operation (libtorch refuses to resize the inter-op pool after it has started).
pub fn set_torch_threads(threads: Option<usize>) {
    let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    tch::set_num_interop_threads(1);
    tch::set_num_threads(threads.max(1) as i32);
}
