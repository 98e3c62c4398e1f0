//! Checkpoints: the weights as safetensors, next to a JSON manifest that says what they are.
//!
//! `DIR/{planner}-{profile}-seed{seed}.safetensors` holds the parameters;
//! `DIR/{planner}-{profile}-seed{seed}.json` the [`Manifest`] (planner, profile, seed, steps, the
//! training data and its content hash, the config hash, the code version, the loss curve and the
//! SHA-256 of the weights file). A checkpoint matches a request when planner, profile, seed,
//! config hash, data description and code version all agree; `bench run` trains any that do not.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::{nn, Device};

pub use crate::data::{data_description, training_data, TrainScenes, TrainingData};
use crate::model::Backbone;
use crate::profile::TRAINING_CODE_VERSION;
use crate::profile::{Method, Profile};
use crate::validation::CurvePoint;
use crate::TrainError;

/// What a checkpoint is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Registry name of the planner.
    pub planner: String,
    /// Training profile.
    pub profile: String,
    /// Seed.
    pub seed: u64,
    /// Optimiser steps done.
    pub steps: usize,
    /// The training data: which scenes (e.g. `generated:train[0..800]`).
    pub data: String,
    /// Content hash of the training scenes.
    pub data_hash: String,
    /// [`Profile::config_hash`] of the planner.
    pub config_hash: String,
    /// The whole profile, for the record.
    pub config: Profile,
    /// What the profile changes from the paper.
    pub differences_from_paper: Vec<String>,
    /// [`TRAINING_CODE_VERSION`] and the crate version.
    pub code_version: String,
    /// SHA-256 of the weights file.
    pub weights_sha256: String,
    /// Wall time of training, s.
    pub train_seconds: f64,
    /// Training samples per second.
    pub samples_per_s: f64,
    /// Device it trained on.
    pub device: String,
    /// Loss curve.
    pub curve: Vec<CurvePoint>,
    /// The weights it started from (`bc-perturb` weights SHA-256 for BPTT under `bptt_from_bc`).
    #[serde(default)]
    pub initialised_from: Option<String>,
    /// The step whose weights were saved, where closed-loop validation chose them (the curve
    /// point with the fewest failures, [`Profile::closed_loop_points`]); `None`: the last step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kept_step: Option<usize>,
}

/// The version string written into manifests.
pub fn code_version() -> String {
    format!("bench {} / training code {}", env!("CARGO_PKG_VERSION"), TRAINING_CODE_VERSION)
}

/// The file stem of a checkpoint.
pub fn stem(planner: &str, profile: &str, seed: u64) -> String {
    format!("{planner}-{profile}-seed{seed}")
}

/// Paths of the weights and the manifest of a checkpoint in `dir`. Imitation planners use the
/// base profile's name (`cpu` for `cpu+w_kl=0.3`): overrides change only the RL planners.
pub fn paths(dir: &Path, planner: &str, profile: &str, seed: u64) -> (PathBuf, PathBuf) {
    let imitation = Method::from_name(planner).is_some_and(|m| !m.is_rl());
    let profile = if imitation { crate::profile::imitation_name(profile) } else { profile.to_string() };
    let s = stem(planner, &profile, seed);
    (dir.join(format!("{s}.safetensors")), dir.join(format!("{s}.json")))
}

fn sha256_file(path: &Path) -> Result<String, TrainError> {
    scenarios::digest::file_sha256_hex(path).map_err(|e| TrainError::io(path, e))
}

/// Removes a file when dropped (nothing once it has been renamed away).
struct RemoveOnDrop<'a>(&'a Path);

impl Drop for RemoveOnDrop<'_> {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(self.0);
    }
}

/// Writes weights and manifest (each atomically: a temporary file, then a rename). The
/// manifest's `weights_sha256` is filled in here.
pub fn save(dir: &Path, vs: &nn::VarStore, manifest: Manifest) -> Result<Manifest, TrainError> {
    save_with(dir, manifest, |tmp| vs.save(tmp))
}

/// [`save`] for named tensors (the RL planners keep several parameter stores in one file).
pub fn save_tensors(dir: &Path, tensors: &[(String, tch::Tensor)], manifest: Manifest) -> Result<Manifest, TrainError> {
    save_with(dir, manifest, |tmp| tch::Tensor::write_safetensors(tensors, tmp))
}

fn save_with(
    dir: &Path,
    mut manifest: Manifest,
    write: impl FnOnce(&Path) -> Result<(), tch::TchError>,
) -> Result<Manifest, TrainError> {
    std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    let (weights, json) = paths(dir, &manifest.planner, &manifest.profile, manifest.seed);
    // libtorch names its own files: the weights go to a temporary name it accepts (ending in
    // `.safetensors`), removed on every error path by the guard.
    scenarios::atomic::check_target(&weights).map_err(|e| TrainError::io(&weights, e))?;
    let tmp = weights.with_extension("tmp.safetensors");
    let _remove_tmp = RemoveOnDrop(&tmp);
    write(&tmp).map_err(|e| TrainError::Torch(format!("{}: {e}", tmp.display())))?;
    manifest.weights_sha256 = sha256_file(&tmp)?;
    std::fs::rename(&tmp, &weights).map_err(|e| TrainError::io(&weights, e))?;
    let text = serde_json::to_string_pretty(&manifest).expect("manifests serialise");
    scenarios::atomic::write(&json, text.as_bytes()).map_err(|e| TrainError::io(&json, e))?;
    Ok(manifest)
}

/// Reads the manifest of a checkpoint, if there is one.
pub fn read_manifest(dir: &Path, planner: &str, profile: &str, seed: u64) -> Result<Option<Manifest>, TrainError> {
    let (_, json) = paths(dir, planner, profile, seed);
    let text = match std::fs::read_to_string(&json) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(TrainError::io(&json, e)),
    };
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| TrainError::Checkpoint { path: json, reason: format!("unreadable manifest: {e}") })
}

/// Why an existing checkpoint does not serve a request, or `None` when it does.
pub fn mismatch(m: &Manifest, method: Method, profile: &Profile, data: &str) -> Option<String> {
    if m.planner != method.name() {
        return Some(format!("it is a {} checkpoint", m.planner));
    }
    if m.config_hash != profile.config_hash(method) {
        return Some(format!("its config hash {} is not the profile's {}", m.config_hash, profile.config_hash(method)));
    }
    if m.data != data {
        return Some(format!("it was trained on {} (wanted {data})", m.data));
    }
    if m.code_version != code_version() {
        return Some(format!("it was trained by {} (this is {})", m.code_version, code_version()));
    }
    if m.steps != profile.settings(method).steps {
        return Some(format!("it has {} steps, the profile {}", m.steps, profile.settings(method).steps));
    }
    None
}

/// A loaded checkpoint: network and manifest.
pub struct Loaded {
    /// Parameters (kept alive with the network).
    pub vs: nn::VarStore,
    /// The network.
    pub net: Backbone,
    /// Its manifest.
    pub manifest: Manifest,
}

/// Loads a checkpoint onto `device`, checking the weights against the manifest's hash.
pub fn load(dir: &Path, planner: &str, profile: &str, seed: u64, device: Device) -> Result<Loaded, TrainError> {
    let (weights, json) = paths(dir, planner, profile, seed);
    let manifest = read_manifest(dir, planner, profile, seed)?
        .ok_or_else(|| TrainError::Checkpoint { path: json.clone(), reason: "no such checkpoint".into() })?;
    let sha = sha256_file(&weights)?;
    if sha != manifest.weights_sha256 {
        return Err(TrainError::Checkpoint {
            path: weights,
            reason: format!("weights hash {sha} differs from the manifest's {}", manifest.weights_sha256),
        });
    }
    let method = Method::from_name(planner)
        .ok_or_else(|| TrainError::Checkpoint { path: json.clone(), reason: format!("unknown planner {planner}") })?;
    if method.is_rl() {
        return Err(TrainError::Checkpoint {
            path: json,
            reason: format!("{planner} is an RL planner (backbone and actor): load it with rl::RlPolicy"),
        });
    }
    let mut vs = nn::VarStore::new(device);
    let net = Backbone::new(&vs.root(), manifest.config.backbone_for(method));
    vs.load(&weights).map_err(|e| TrainError::Checkpoint { path: weights.clone(), reason: e.to_string() })?;
    vs.freeze();
    Ok(Loaded { vs, net, manifest })
}

/// Why the checkpoint whose manifest is `m` does not serve (`method`, `profile`), judged on the
/// manifests alone (the weights' hash is checked by [`status`] and [`load`]).
fn manifest_problem(dir: &Path, m: &Manifest, method: Method, profile: &Profile) -> Option<String> {
    if let Some(why) = mismatch(m, method, profile, &data_description(profile)) {
        return Some(why);
    }
    let from = m.initialised_from.as_ref()?;
    match read_manifest(dir, "bc-perturb", &profile.name, m.seed) {
        Ok(Some(bc)) if &bc.weights_sha256 == from => None,
        _ => Some("the bc-perturb checkpoint it started from has changed or is gone".into()),
    }
}

/// Why a checkpoint cannot serve a run ([`status`]): `bench run` and `bench train` train it
/// (again), and a planner asked to run from it says why it cannot.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Unusable {
    /// There is no checkpoint yet.
    #[error("no checkpoint yet")]
    Missing,
    /// It was trained under another configuration, data or code, or from a BC-perturb
    /// checkpoint that has changed since (the reason says which).
    #[error("{0}")]
    Stale(String),
    /// Its files cannot be read, or its weights do not match its manifest.
    #[error("{0}")]
    Damaged(String),
}

/// Whether the checkpoint of (`method`, `profile`, `seed`) in `dir` can be used; the reason
/// when it cannot (missing, stale, damaged).
pub fn status(dir: &Path, method: Method, profile: &Profile, seed: u64) -> Result<(), Unusable> {
    read_checked(dir, method, profile, seed).map(|_| ())
}

/// The manifest of (`method`, `profile`, `seed`), if there is one and it serves the profile.
fn usable_manifest(dir: &Path, method: Method, profile: &Profile, seed: u64) -> Result<Manifest, Unusable> {
    let m = read_manifest(dir, method.name(), &profile.name, seed)
        .map_err(|e| Unusable::Damaged(e.to_string()))?
        .ok_or(Unusable::Missing)?;
    match manifest_problem(dir, &m, method, profile) {
        Some(why) => Err(Unusable::Stale(why)),
        None => Ok(m),
    }
}

/// The weights file and manifest of (`method`, `profile`, `seed`) if the checkpoint can be used
/// (as [`status`] says); the weights are hashed here, so read them right after.
pub fn read_checked(dir: &Path, method: Method, profile: &Profile, seed: u64) -> Result<(PathBuf, Manifest), Unusable> {
    let m = usable_manifest(dir, method, profile, seed)?;
    let (weights, _) = paths(dir, method.name(), &profile.name, seed);
    match sha256_file(&weights) {
        Ok(sha) if sha == m.weights_sha256 => Ok((weights, m)),
        Ok(_) => Err(Unusable::Damaged("its weights file does not match its manifest".into())),
        Err(e) => Err(Unusable::Damaged(e.to_string())),
    }
}

/// Loads the checkpoint of (`method`, `profile`, `seed`) if it can be used (as [`status`] says),
/// reading and hashing its weights once.
pub fn load_usable(
    dir: &Path,
    method: Method,
    profile: &Profile,
    seed: u64,
    device: Device,
) -> Result<Loaded, Unusable> {
    // Read first only to tell a missing checkpoint from a damaged one; the manifest judged is the
    // one `load` reads with the weights, judged once.
    let damaged = |e: TrainError| Unusable::Damaged(e.to_string());
    if read_manifest(dir, method.name(), &profile.name, seed).map_err(damaged)?.is_none() {
        return Err(Unusable::Missing);
    }
    let loaded = load(dir, method.name(), &profile.name, seed, device).map_err(damaged)?;
    match manifest_problem(dir, &loaded.manifest, method, profile) {
        Some(why) => Err(Unusable::Stale(why)),
        None => Ok(loaded),
    }
}
