//! A whole run: every (planner, seed) unit over a scene set, written to a run directory that
//! can be interrupted and resumed.
//!
//! `DIR/manifest.json` describes the run (scene set and its hash, simulator settings, planners,
//! seeds, versions, the command). Each unit's files are written when the unit is complete
//! ([`crate::results`]); a rerun skips every unit whose scenes file exists and validates, so a
//! killed run resumed with the same command ends with the same results as an uninterrupted one.
//! `DIR/summary.json` is rewritten from the unit files at the end.

use std::path::{Path, PathBuf};

use scenarios::Scene;
use serde_json::{json, Value};

use crate::planner::{Planner, PlannerError};
use crate::results::{self, ResultsError, SceneRow};
use crate::runner::{simulate, SimConfig};
use crate::summary::{planners_summary, KEYS};

/// Errors of a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A planner could not be built.
    #[error(transparent)]
    Planner(#[from] PlannerError),
    /// A result file could not be read or written.
    #[error(transparent)]
    Results(#[from] ResultsError),
    /// The run directory holds another run.
    #[error("{path}: {what}")]
    Mismatch {
        /// The manifest.
        path: PathBuf,
        /// What differs.
        what: String,
    },
}

/// What to run.
pub struct RunSpec<'a> {
    /// Run directory.
    pub dir: &'a Path,
    /// Name of the scene set (for the manifest).
    pub set_name: String,
    /// Content hash of the scene set.
    pub set_hash: String,
    /// The scenes.
    pub scenes: &'a [Scene],
    /// Planner names, in table order.
    pub planners: &'a [String],
    /// Seeds.
    pub seeds: &'a [u64],
    /// Simulator settings.
    pub config: SimConfig,
    /// The command line, for the manifest.
    pub command: Vec<String>,
}

/// Builds a planner by its registry name.
pub type PlannerFactory<'a> = &'a dyn Fn(&str) -> Result<Box<dyn Planner>, PlannerError>;

/// How a unit went.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum UnitStatus {
    /// Simulated now.
    Ran,
    /// Found complete in the run directory.
    Resumed,
}

fn manifest_json(spec: &RunSpec<'_>) -> Value {
    json!({
        "bench_version": env!("CARGO_PKG_VERSION"),
        "command": spec.command,
        "scenes": { "set": spec.set_name, "count": spec.scenes.len(), "set_hash": spec.set_hash },
        "simulator": {
            "max_yaw_rate_radps": spec.config.limits.max_yaw_rate_radps,
            "max_accel_mps2": spec.config.limits.max_accel_mps2,
            "allow_reverse": spec.config.limits.allow_reverse,
            "step_budget_s": spec.config.step_budget.as_secs_f64(),
        },
        "planners": spec.planners,
        "seeds": spec.seeds,
    })
}

fn check_manifest(spec: &RunSpec<'_>) -> Result<(), RunError> {
    let path = spec.dir.join("manifest.json");
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(()) };
    let old: Value = serde_json::from_str(&text)
        .map_err(|e| RunError::Mismatch { path: path.clone(), what: format!("unreadable manifest: {e}") })?;
    let new = manifest_json(spec);
    for key in ["scenes", "simulator"] {
        if old[key] != new[key] {
            return Err(RunError::Mismatch {
                path,
                what: format!(
                    "this directory holds a run with other {key} ({} vs {}); use another --out",
                    old[key], new[key]
                ),
            });
        }
    }
    Ok(())
}

fn write_json(path: &Path, v: &Value) -> Result<(), RunError> {
    let tmp = path.with_extension("json.tmp");
    let io = |source| RunError::Results(ResultsError::Io { path: path.to_path_buf(), source });
    std::fs::create_dir_all(path.parent().unwrap_or(Path::new("."))).map_err(io)?;
    std::fs::write(&tmp, serde_json::to_string_pretty(v).expect("JSON values serialise")).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Loads a finished unit if its scenes file exists and matches the scene set.
fn load_unit(spec: &RunSpec<'_>, planner: &str, seed: u64) -> Option<Vec<SceneRow>> {
    let (scenes_file, _) = results::unit_files(spec.dir, planner, seed);
    if !scenes_file.exists() {
        return None;
    }
    match results::read_scenes(&scenes_file) {
        Ok(rows)
            if rows.len() == spec.scenes.len() && rows.iter().zip(spec.scenes).all(|(r, s)| r.scene_id == s.id) =>
        {
            Some(rows)
        }
        Ok(_) => {
            tracing::warn!("{}: does not match the scene set; running the unit again", scenes_file.display());
            None
        }
        Err(e) => {
            tracing::warn!("{e}; running the unit again");
            None
        }
    }
}

/// Runs (or resumes) every unit of `spec`. `make` builds a planner by name; `on_unit` is told
/// about each unit as it starts (planner, seed, status) and `progress` about scene-frames done.
pub fn run(
    spec: &RunSpec<'_>,
    make: PlannerFactory<'_>,
    mut on_unit: impl FnMut(&str, u64, &UnitStatus),
    mut progress: impl FnMut(usize),
) -> Result<Value, RunError> {
    // Build every planner first, so an unknown or unavailable one fails before anything is
    // written or simulated.
    let mut planners: Vec<Box<dyn Planner>> = spec.planners.iter().map(|n| make(n)).collect::<Result<_, _>>()?;
    check_manifest(spec)?;
    write_json(&spec.dir.join("manifest.json"), &manifest_json(spec))?;
    let indexed: Vec<(usize, &Scene)> = spec.scenes.iter().enumerate().collect();
    let mut units: Vec<(String, u64, Vec<SceneRow>)> = Vec::new();
    let mut failures: Vec<String> = Vec::new();
    for (name, planner) in spec.planners.iter().zip(planners.iter_mut()) {
        for &seed in spec.seeds {
            let rows = match load_unit(spec, name, seed) {
                Some(rows) => {
                    on_unit(name, seed, &UnitStatus::Resumed);
                    rows
                }
                None => {
                    on_unit(name, seed, &UnitStatus::Ran);
                    let runs = simulate(planner.as_mut(), &indexed, seed, &spec.config, &mut progress);
                    results::write_unit(spec.dir, name, seed, &runs)?;
                    results::rows_of(&runs)
                }
            };
            for r in rows.iter().filter(|r| r.error.is_some()) {
                failures.push(format!("{name} seed {seed} scene {}: {}", r.scene_id, r.error.as_deref().unwrap_or("")));
            }
            units.push((name.clone(), seed, rows));
        }
    }
    let summary = summary_json(spec.planners, &units, manifest_json(spec), failures);
    write_json(&spec.dir.join("summary.json"), &summary)?;
    Ok(summary)
}

fn summary_json(
    planners: &[String],
    units: &[(String, u64, Vec<SceneRow>)],
    manifest: Value,
    failures: Vec<String>,
) -> Value {
    let keys: serde_json::Map<String, Value> =
        KEYS.iter().map(|(k, d)| (k.to_string(), Value::String(d.to_string()))).collect();
    json!({
        "planners": planners_summary(planners, units),
        "manifest": manifest,
        "keys": keys,
        "planner_failures": failures,
    })
}

/// The manifest of the run in `dir`.
pub fn read_manifest(dir: &Path) -> Result<Value, RunError> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|source| RunError::Results(ResultsError::Io { path: path.clone(), source }))?;
    serde_json::from_str(&text).map_err(|e| RunError::Mismatch { path, what: format!("unreadable manifest: {e}") })
}

/// Planner names and seeds of a manifest, in table order.
pub fn manifest_units(manifest: &Value, path: &Path) -> Result<(Vec<String>, Vec<u64>), RunError> {
    let bad = |what: &str| RunError::Mismatch { path: path.join("manifest.json"), what: what.to_string() };
    let planners = manifest["planners"]
        .as_array()
        .and_then(|a| a.iter().map(|v| v.as_str().map(str::to_string)).collect::<Option<Vec<_>>>())
        .ok_or_else(|| bad("`planners` is not a list of names"))?;
    let seeds = manifest["seeds"]
        .as_array()
        .and_then(|a| a.iter().map(Value::as_u64).collect::<Option<Vec<_>>>())
        .ok_or_else(|| bad("`seeds` is not a list of integers"))?;
    Ok((planners, seeds))
}

/// Rewrites `DIR/summary.json` from the manifest and the unit files of a finished run (what
/// `bench report` does before it draws tables), and returns it. Every unit must be complete.
pub fn summarise_dir(dir: &Path) -> Result<Value, RunError> {
    let manifest = read_manifest(dir)?;
    let (planners, seeds) = manifest_units(&manifest, dir)?;
    let mut units = Vec::new();
    let mut failures = Vec::new();
    for name in &planners {
        for &seed in &seeds {
            let (scenes_file, _) = results::unit_files(dir, name, seed);
            if !scenes_file.exists() {
                return Err(RunError::Mismatch {
                    path: scenes_file,
                    what: format!(
                        "unit {name} seed {seed} is not finished; run the same `bench run` again to resume it"
                    ),
                });
            }
            let rows = results::read_scenes(&scenes_file)?;
            for r in rows.iter().filter(|r| r.error.is_some()) {
                failures.push(format!("{name} seed {seed} scene {}: {}", r.scene_id, r.error.as_deref().unwrap_or("")));
            }
            units.push((name.clone(), seed, rows));
        }
    }
    let summary = summary_json(&planners, &units, manifest, failures);
    write_json(&dir.join("summary.json"), &summary)?;
    Ok(summary)
}
