//! The documents of a run directory as types: `manifest.json` ([`RunManifest`]: what the run is)
//! and `summary.json` ([`RunSummary`]: every planner's metrics over seeds). They are written and
//! read through these types only, so each field is named once, and a document that lacks one is
//! refused with the field's name instead of being read as zeros.
//!
//! Fields are declared in alphabetical order, the order the manifests written before they were
//! typed had (a JSON object sorted by key): a document rewritten by this code differs from an
//! older one only where its content does.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::agents::AgentMode;
use crate::runner::SimConfig;
use crate::shard::Shard;
use crate::summary::OverSeeds;

/// `DIR/manifest.json`: the scene set and its hash, the simulator settings, the scenes per work
/// unit, planners, seeds, shard, what the learned planners ran from, the checksums of every
/// result file, the version and the command. (`Default` is an empty manifest, for tests and
/// benchmarks that put a `FinishedRun` together by hand.)
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunManifest {
    /// The version of bench that wrote it.
    pub bench_version: String,
    /// What the learned and TorchScript planners ran from, by planner and then seed (as text);
    /// `None` (`null`) when no planner runs from a file. A directory whose manifest names another
    /// record for the same (planner, seed) is refused, so results of two checkpoints, or of a
    /// module file changed under the same name, never mix.
    pub checkpoints: Option<CheckpointRecords>,
    /// The SHA-256 of every result file, keyed by its path inside the run directory
    /// ([`crate::experiment::Checksums`]).
    #[serde(default)]
    pub checksums: BTreeMap<String, String>,
    /// The command line.
    pub command: Vec<String>,
    /// The run directories a `bench merge` put together; absent for a run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merged_from: Option<Vec<String>>,
    /// Each planner's name and the key of its files ([`crate::results::file_key`]).
    pub planner_files: BTreeMap<String, String>,
    /// Planner names, in table order.
    pub planners: Vec<String>,
    /// For each planner that declares itself deterministic, with two seeds or more: the seed it
    /// is simulated at and the seeds skipped ([`RunManifest::results_seed`]).
    pub run_once: BTreeMap<String, RunOnce>,
    /// Scenes per work unit.
    pub scene_block: usize,
    /// The scene set.
    pub scenes: SceneSetRecord,
    /// Seeds, in order.
    pub seeds: Vec<u64>,
    /// The part of the work this process did; `None` for all of it.
    pub shard: Option<Shard>,
    /// The simulator's settings.
    pub simulator: SimulatorRecord,
}

impl RunManifest {
    /// The seed whose result files hold the results of (`planner`, `seed`): `seed` itself, or
    /// for a seed skipped because the planner is deterministic ([`RunManifest::run_once`]), the
    /// seed it was simulated at.
    pub fn results_seed(&self, planner: &str, seed: u64) -> u64 {
        match self.run_once.get(planner) {
            Some(once) if once.skipped_seeds.contains(&seed) => once.ran_seed,
            _ => seed,
        }
    }
}

/// The scene set of a run.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SceneSetRecord {
    /// Number of scenes.
    pub count: usize,
    /// Its name (`heldout`, a directory, …).
    pub set: String,
    /// Content hash of the scenes ([`scenarios::stats::set_hash`]).
    pub set_hash: String,
}

/// The simulator's settings as a manifest records them: two runs share a directory only when
/// these agree.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SimulatorRecord {
    /// Whether the other agents replay their log or react (a manifest written before this was
    /// recorded replayed the log).
    #[serde(default)]
    pub agents: AgentMode,
    /// Whether the ego may reverse.
    pub allow_reverse: bool,
    /// Largest |acceleration| of the ego's unicycle, m/s².
    pub max_accel_mps2: f64,
    /// Largest |yaw rate| of the ego's unicycle, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Whether planners are shown the route and goal.
    pub route: bool,
    /// Longest a planner may take for one lockstep call, s.
    pub step_budget_s: f64,
}

impl SimulatorRecord {
    /// The record of `config`.
    pub fn of(config: &SimConfig) -> SimulatorRecord {
        SimulatorRecord {
            agents: config.agents,
            allow_reverse: config.limits.allow_reverse,
            max_accel_mps2: config.limits.max_accel_mps2,
            max_yaw_rate_radps: config.limits.max_yaw_rate_radps,
            route: config.route,
            step_budget_s: config.step_budget.as_secs_f64(),
        }
    }
}

/// A deterministic planner simulated at one seed of several.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunOnce {
    /// The seed its first block was also simulated at to check that it is deterministic, once
    /// that check is done.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checked_seed: Option<u64>,
    /// The seed it is simulated at.
    pub ran_seed: u64,
    /// The seeds whose results are those of `ran_seed`.
    pub skipped_seeds: Vec<u64>,
}

/// What a learned or TorchScript planner ran from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum CheckpointRecord {
    /// A checkpoint of `bench train`.
    Trained {
        /// The training configuration's hash.
        config_hash: String,
        /// Its profile.
        profile: String,
        /// Optimiser steps.
        steps: usize,
        /// SHA-256 of the weights.
        weights_sha256: String,
    },
    /// A TorchScript module file.
    Module {
        /// SHA-256 of the file.
        module_sha256: String,
    },
}

/// The checkpoints a run ran, by planner and then seed (as text).
pub type CheckpointRecords = BTreeMap<String, BTreeMap<String, CheckpointRecord>>;

/// `DIR/summary.json`: every planner's metrics over seeds, the run's manifest, what each metric
/// means, and the scenes planners failed on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The planners whose seeds gave identical results
    /// ([`crate::summary::deterministic_planners`]).
    pub deterministic_planners: Vec<String>,
    /// What each metric key means ([`crate::summary::KEYS`]).
    pub keys: BTreeMap<String, String>,
    /// The run's manifest.
    pub manifest: RunManifest,
    /// `PLANNER seed S scene ID: ERROR` for every scene a planner failed on.
    pub planner_failures: Vec<String>,
    /// Each planner's metrics ([`crate::summary::planners_summary`]).
    pub planners: BTreeMap<String, PlannerSummary>,
}

/// One planner's metrics over seeds, keyed as [`crate::summary::KEYS`].
pub type PlannerSummary = BTreeMap<String, OverSeeds>;

impl RunSummary {
    /// The metric `key` of `planner`, where the summary has it.
    pub fn metric(&self, planner: &str, key: &str) -> Option<&OverSeeds> {
        self.planners.get(planner)?.get(key)
    }
}

/// `f64` fields whose missing value (NaN) JSON writes as `null`: read back as NaN.
pub(crate) mod nan_as_null {
    use serde::{Deserialize, Deserializer};

    /// A number, or NaN for `null`.
    pub fn number<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    /// A list of numbers, NaN for each `null`.
    pub fn numbers<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Ok(Vec::<Option<f64>>::deserialize(d)?.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn manifest() -> RunManifest {
        let mut checkpoints = CheckpointRecords::new();
        checkpoints.insert(
            "bptt".into(),
            BTreeMap::from([(
                "0".into(),
                CheckpointRecord::Trained {
                    config_hash: "abc".into(),
                    profile: "smoke".into(),
                    steps: 60,
                    weights_sha256: "00".into(),
                },
            )]),
        );
        checkpoints.insert(
            "torchscript:m.pt".into(),
            BTreeMap::from([("0".into(), CheckpointRecord::Module { module_sha256: "ff".into() })]),
        );
        RunManifest {
            bench_version: "0.1.0".into(),
            checkpoints: Some(checkpoints),
            checksums: BTreeMap::from([("units/idm_s0.scenes.parquet".into(), "12".into())]),
            command: vec!["bench".into(), "run".into()],
            merged_from: None,
            planner_files: BTreeMap::from([("idm".into(), "idm".into())]),
            planners: vec!["idm".into(), "bptt".into()],
            run_once: BTreeMap::from([(
                "idm".into(),
                RunOnce { checked_seed: Some(1), ran_seed: 0, skipped_seeds: vec![1, 2] },
            )]),
            scene_block: 25,
            scenes: SceneSetRecord { count: 3, set: "heldout".into(), set_hash: "h".into() },
            seeds: vec![0, 1, 2],
            shard: Some(Shard { count: 4, index: 1 }),
            simulator: SimulatorRecord::of(&SimConfig::default()),
        }
    }

    #[test]
    fn a_manifest_reads_back_as_written_with_its_keys_sorted() {
        let m = manifest();
        let text = serde_json::to_string_pretty(&m).unwrap();
        assert_eq!(serde_json::from_str::<RunManifest>(&text).unwrap(), m);
        // Written in key order, as an untyped JSON object is: the same content, the same bytes.
        let untyped: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(serde_json::to_string_pretty(&untyped).unwrap(), text);
        assert_eq!(m.results_seed("idm", 2), 0);
        assert_eq!(m.results_seed("idm", 0), 0);
        assert_eq!(m.results_seed("bptt", 2), 2);
    }

    #[test]
    fn a_manifest_without_a_simulator_setting_is_refused_by_name() {
        let mut v = serde_json::to_value(manifest()).unwrap();
        v["simulator"].as_object_mut().unwrap().remove("agents");
        let old = serde_json::from_value::<RunManifest>(v.clone()).unwrap();
        assert_eq!(old.simulator.agents, AgentMode::Log, "written before the agents were recorded: replayed");
        v["simulator"].as_object_mut().unwrap().remove("route");
        let e = serde_json::from_value::<RunManifest>(v).unwrap_err().to_string();
        assert!(e.contains("route"), "{e}");
    }

    #[test]
    fn missing_metrics_read_back_as_nan() {
        let o = OverSeeds {
            boot95: None,
            iqm: None,
            iqm95: None,
            mean: f64::NAN,
            per_seed: vec![1.0, f64::NAN],
            std: None,
            t95: Some([0.5, 1.5]),
        };
        let text = serde_json::to_string(&o).unwrap();
        assert!(text.contains("\"mean\":null"), "{text}");
        let back: OverSeeds = serde_json::from_str(&text).unwrap();
        assert!(back.mean.is_nan() && back.per_seed[1].is_nan());
        assert_eq!((back.per_seed[0], back.t95, back.iqm), (1.0, Some([0.5, 1.5]), None));
    }
}
