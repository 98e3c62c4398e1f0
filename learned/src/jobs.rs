//! What to train and in which order, and what a run records of the checkpoints it ran: the
//! decisions of `bench train` and of `bench run`'s training of missing checkpoints.
//!
//! - A checkpoint is trained when it is missing or stale ([`checkpoint::status`]).
//! - A planner that starts from BC-perturb ([`Method::starts_from_bc`]) goes stale when that
//!   BC-perturb is trained again, and its BC-perturb is trained first when it is not ready.
//! - Jobs go seed by seed, BC-perturb of a seed before the planners that start from it, so a job
//!   stopped half way leaves whole seeds.

use std::collections::BTreeMap;
use std::path::Path;

use crate::checkpoint;
use crate::profile::{Method, Profile};
use crate::TrainError;
use tch::Device;

/// One checkpoint to train, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Job {
    /// The planner.
    pub method: Method,
    /// Its seed.
    pub seed: u64,
    /// Why it is trained (missing, stale, forced, needed first by another).
    pub why: String,
}

impl Job {
    fn is(&self, method: Method, seed: u64) -> bool {
        self.method == method && self.seed == seed
    }
}

/// The stable key of a training job, by which `bench train --shard I/N` splits the jobs.
pub fn shard_key(method: Method, seed: u64, profile: &Profile) -> String {
    format!("train;planner={};seed={seed};profile={}", method.name(), profile.name)
}

/// The jobs `bench run` trains before it runs `methods` over `seeds`: every missing or stale
/// checkpoint, then every planner whose BC-perturb is among them.
pub fn for_run(models: &Path, methods: &[Method], profile: &Profile, seeds: &[u64]) -> Vec<Job> {
    let mut jobs = Vec::new();
    for &method in methods {
        for &seed in seeds {
            if let Err(why) = checkpoint::status(models, method, profile, seed) {
                jobs.push(Job { method, seed, why: why.to_string() });
            }
        }
    }
    let retrained: Vec<u64> = jobs.iter().filter(|j| j.method == Method::BcPerturb).map(|j| j.seed).collect();
    for seed in retrained {
        for &method in methods.iter().filter(|m| m.starts_from_bc(profile)) {
            if !jobs.iter().any(|j| j.is(method, seed)) {
                jobs.push(Job { method, seed, why: format!("its bc-perturb seed {seed} is trained again") });
            }
        }
    }
    jobs
}

/// The jobs `bench train` runs: each (planner, seed) of this shard whose checkpoint is missing,
/// stale, or `force`d; the second list holds the ones skipped because a matching checkpoint
/// exists.
pub fn for_train(
    models: &Path,
    methods: &[Method],
    profile: &Profile,
    seeds: &[u64],
    force: bool,
    in_shard: impl Fn(&str) -> bool,
) -> (Vec<Job>, Vec<(Method, u64)>) {
    let (mut jobs, mut skipped) = (Vec::new(), Vec::new());
    for &method in methods {
        for &seed in seeds {
            if !in_shard(&shard_key(method, seed, profile)) {
                continue;
            }
            match checkpoint::status(models, method, profile, seed) {
                Ok(()) if !force => skipped.push((method, seed)),
                Ok(()) => jobs.push(Job { method, seed, why: "--force".into() }),
                Err(why) => jobs.push(Job { method, seed, why: why.to_string() }),
            }
        }
    }
    (jobs, skipped)
}

/// `jobs` in the order they are trained, with the BC-perturb each one starts from added where it
/// is not ready (its `why` names the planner that needs it).
pub fn schedule(models: &Path, jobs: &[Job], profile: &Profile) -> Vec<Job> {
    let mut out = jobs.to_vec();
    for j in jobs {
        if j.method.starts_from_bc(profile)
            && !out.iter().any(|o| o.is(Method::BcPerturb, j.seed))
            && checkpoint::status(models, Method::BcPerturb, profile, j.seed).is_err()
        {
            let why = format!("{} seed {} starts from it, and it is not ready", j.method.name(), j.seed);
            out.push(Job { method: Method::BcPerturb, seed: j.seed, why });
        }
    }
    out.sort_by_key(|j| (j.seed, j.method.starts_from_bc(profile)));
    out
}

/// The time the `remaining` training jobs will take, from the ones `done` (planner, seconds):
/// each remaining job as long as the mean of the done jobs of its planner, or of all done jobs
/// where its planner has none yet; `None` before the first job ends.
pub fn time_left_s(done: &[(Method, f64)], remaining: &[Job]) -> Option<f64> {
    let mean = |of: &dyn Fn(&Method) -> bool| {
        let secs: Vec<f64> = done.iter().filter(|(m, _)| of(m)).map(|(_, s)| *s).collect();
        (!secs.is_empty()).then(|| secs.iter().sum::<f64>() / secs.len() as f64)
    };
    let overall = mean(&|_| true)?;
    Some(remaining.iter().map(|j| mean(&|d| *d == j.method).unwrap_or(overall)).sum())
}

/// What a run records of the checkpoints its learned planners ran (kept in the run's manifest,
/// so the harness can refuse to mix results of two checkpoints).
pub use harness::manifest::{CheckpointRecord, CheckpointRecords};

/// The records of `methods` at `seeds`, their checkpoints all ready; each manifest (loss curves)
/// is copied into `training` for the report.
pub fn record(
    models: &Path,
    methods: &[Method],
    profile: &Profile,
    seeds: &[u64],
    training: &Path,
) -> Result<CheckpointRecords, TrainError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| TrainError::Io { path, source }
    };
    std::fs::create_dir_all(training).map_err(io(training))?;
    let mut out = CheckpointRecords::new();
    for &m in methods {
        let mut per_seed = BTreeMap::new();
        for &seed in seeds {
            let (_, json) = checkpoint::paths(models, m.name(), &profile.name, seed);
            let manifest = checkpoint::read_manifest(models, m.name(), &profile.name, seed)?.ok_or_else(|| {
                TrainError::Checkpoint { path: json.clone(), reason: "missing, though just trained or checked".into() }
            })?;
            per_seed.insert(
                seed.to_string(),
                CheckpointRecord::Trained {
                    config_hash: manifest.config_hash,
                    profile: manifest.profile,
                    steps: manifest.steps,
                    weights_sha256: manifest.weights_sha256,
                },
            );
            let copy = training.join(json.file_name().expect("a file name"));
            std::fs::copy(&json, &copy).map_err(io(&copy))?;
        }
        out.insert(m.name().to_string(), per_seed);
    }
    Ok(out)
}

/// Trains `method` for `seed` under `profile` on `data` and writes its checkpoint into `dir`.
pub fn train_and_save(
    method: Method,
    profile: &Profile,
    seed: u64,
    data: &checkpoint::TrainingData,
    dir: &Path,
    device: Device,
    on_event: impl FnMut(crate::validation::TrainEvent<'_>),
) -> Result<checkpoint::Manifest, TrainError> {
    let init = if method.starts_from_bc(profile) {
        Some(checkpoint::load_usable(dir, Method::BcPerturb, profile, seed, device).map_err(|why| {
            TrainError::Checkpoint {
                path: checkpoint::paths(dir, "bc-perturb", &profile.name, seed).1,
                reason: format!(
                    "{} of the {} profile starts from bc-perturb seed {seed}, which is not ready: {why}",
                    method.name(),
                    profile.name
                ),
            }
        })?)
    } else {
        None
    };
    let mut manifest = checkpoint::Manifest {
        planner: method.name().into(),
        profile: if method.is_rl() { profile.name.clone() } else { profile.imitation_name() },
        seed,
        steps: profile.settings(method).steps,
        data: data.description.clone(),
        data_hash: data.hash.clone(),
        config_hash: profile.config_hash(method),
        config: profile.clone(),
        differences_from_paper: profile.differences(),
        code_version: checkpoint::code_version(),
        weights_sha256: String::new(),
        train_seconds: 0.0,
        samples_per_s: 0.0,
        device: format!("{device:?}"),
        curve: Vec::new(),
        initialised_from: init.as_ref().map(|l| l.manifest.weights_sha256.clone()),
        kept_step: None,
    };
    if method.is_rl() {
        let bc = init.as_ref().expect("RL planners start from BC-perturb");
        let t = crate::rl::train(method, profile, seed, &data.train, &data.val, device, bc, on_event)?;
        (manifest.train_seconds, manifest.samples_per_s, manifest.curve) = (t.seconds, t.samples_per_s, t.curve);
        manifest.kept_step = t.kept_step;
        return checkpoint::save_tensors(dir, &t.tensors, manifest);
    }
    let t = crate::train::train(
        method,
        profile,
        seed,
        &data.train,
        &data.val,
        device,
        init.as_ref().map(|l| &l.vs),
        on_event,
    )?;
    (manifest.train_seconds, manifest.samples_per_s, manifest.curve) = (t.seconds, t.samples_per_s, t.curve);
    manifest.kept_step = t.kept_step;
    checkpoint::save(dir, &t.vs, manifest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use Method::{BcPerturb, Bptt, Ppo, Sac};

    fn job(method: Method, seed: u64) -> Job {
        Job { method, seed, why: String::new() }
    }

    #[test]
    fn the_time_left_counts_each_remaining_job_by_its_planner() {
        assert_eq!(time_left_s(&[], &[job(BcPerturb, 0)]), None);
        let done = [(BcPerturb, 100.0), (BcPerturb, 200.0), (Sac, 600.0)];
        // A BC-perturb at its mean (150 s), a SAC at its own (600 s), a PPO (none done yet) at
        // the mean of all done (300 s).
        let left = time_left_s(&done, &[job(BcPerturb, 1), job(Sac, 1), job(Ppo, 1)]).unwrap();
        assert!((left - 1050.0).abs() < 1e-9, "{left}");
    }

    #[test]
    fn a_planner_from_bc_gets_its_bc_first_and_seeds_stay_whole() {
        let profile = Profile::named("smoke").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let empty = dir.path();
        let from_bc: Vec<Method> = crate::METHODS.into_iter().filter(|m| m.starts_from_bc(&profile)).collect();
        assert!(!from_bc.is_empty(), "the smoke profile starts some planner from BC-perturb");
        let m = from_bc[0];
        let order = schedule(empty, &[job(m, 1), job(Bptt, 0), job(m, 0)], &profile);
        let keys: Vec<(Method, u64)> = order.iter().map(|j| (j.method, j.seed)).collect();
        let bc0 = keys.iter().position(|&k| k == (BcPerturb, 0)).expect("bc-perturb seed 0 added");
        let bc1 = keys.iter().position(|&k| k == (BcPerturb, 1)).expect("bc-perturb seed 1 added");
        assert!(bc0 < keys.iter().position(|&k| k == (m, 0)).unwrap());
        assert!(keys.iter().position(|&k| k == (m, 0)).unwrap() < bc1, "seed 0 ends before seed 1: {keys:?}");
        assert!(order[bc1].why.contains(m.name()));
        // A run of the same planners on no checkpoints trains every one of them.
        assert_eq!(for_run(empty, &[BcPerturb, m], &profile, &[0, 1]).len(), 4);
    }
}
