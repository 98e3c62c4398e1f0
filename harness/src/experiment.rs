//! A whole run: every (planner, seed) unit over a scene set, written to a run directory that
//! can be interrupted and resumed.
//!
//! `DIR/manifest.json` describes the run (scene set and its hash, simulator settings, scenes per
//! work unit, planners, seeds, shard, versions, the command). The work is cut into units of
//! (planner, seed, block of scenes) ([`crate::shard`]); each unit's files are written when it is
//! complete ([`crate::results`]), and a rerun skips every unit whose files exist and validate,
//! so a killed run resumed with the same command ends with the same results as an uninterrupted
//! one. A shard runs only its units; [`merge`] puts shards (or runs) together. Once every unit of a
//! (planner, seed) is there its unit files are assembled, and `DIR/summary.json` is rewritten
//! from the unit files at the end.

use std::path::{Path, PathBuf};

use scenarios::Scene;

use crate::manifest::{CheckpointRecords, RunManifest, RunOnce, RunSummary, SceneSetRecord, SimulatorRecord};
use crate::planner::{Planner, PlannerError};
use crate::results::{self, ResultsError, SceneRow};
use crate::runner::{simulate, SimConfig};
use crate::shard::{self, Block, Shard, WorkUnit};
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
    /// Another process is using the run directory.
    #[error("{path}: {what}")]
    Locked {
        /// The lock file.
        path: PathBuf,
        /// Who holds it.
        what: String,
    },
    /// A planner that declares itself deterministic ([`Planner::deterministic`]) gave other
    /// results at another seed.
    #[error(
        "planner `{planner}` declares itself deterministic, but seed {seed} gave other results than seed {first} on scene {scene}; it must not declare it (Planner::deterministic), or must not depend on the seed"
    )]
    NotDeterministic {
        /// Planner name.
        planner: String,
        /// The seed simulated for the whole set.
        first: u64,
        /// The seed of the check.
        seed: u64,
        /// The first scene id whose results differ.
        scene: String,
    },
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
    /// Scenes per work unit ([`crate::shard::DEFAULT_SCENE_BLOCK`] unless set).
    pub scene_block: usize,
    /// The part of the work this process does; `None` for all of it.
    pub shard: Option<Shard>,
    /// What the learned and TorchScript planners run from, by planner and seed (a checkpoint's
    /// record, or a module file's SHA-256; `None` when no planner runs from a file). A directory
    /// whose manifest names another record for the same (planner, seed) is refused, so results
    /// of two checkpoints, or of a module file changed under the same name, never mix.
    pub checkpoints: Option<CheckpointRecords>,
}

impl<'a> RunSpec<'a> {
    /// A run of `planners` at `seeds` over `scenes` (the set called `set_name`, its content hash
    /// computed here) into `dir`: the default simulator and scene block, the whole work, no
    /// checkpoints and no command line. What tests and outside crates start from, changing the
    /// fields they need.
    pub fn new(dir: &'a Path, set_name: &str, scenes: &'a [Scene], planners: &'a [String], seeds: &'a [u64]) -> Self {
        RunSpec {
            dir,
            set_name: set_name.into(),
            set_hash: scenarios::stats::set_hash(scenes),
            scenes,
            planners,
            seeds,
            config: SimConfig::default(),
            command: Vec::new(),
            scene_block: crate::shard::DEFAULT_SCENE_BLOCK,
            shard: None,
            checkpoints: None,
        }
    }
}

/// The lock file of a run directory.
pub const LOCK_FILE: &str = ".bench.lock";

/// An exclusive hold on a run directory: an advisory lock (`flock`) on `DIR/.bench.lock`, so two
/// processes never write one directory at once (`run`, `merge` and `report` take it). The kernel
/// releases the lock when its process ends however it ends, so a lock left by a dead process is
/// simply taken over; the file keeps the holder's process id for the message another process
/// gets. Within one process the hold is shared: the binary holds it over a whole `bench run`
/// (simulation, then report) while the library calls inside take it again.
pub struct RunLock {
    key: PathBuf,
}

/// The run directories this process holds locked: each one's open lock file and its holders.
type HeldLocks = std::sync::Mutex<std::collections::HashMap<PathBuf, (std::fs::File, usize)>>;

fn held_locks() -> &'static HeldLocks {
    static HELD: std::sync::OnceLock<HeldLocks> = std::sync::OnceLock::new();
    HELD.get_or_init(Default::default)
}

impl RunLock {
    /// Takes the lock of `dir` (created if missing), or says which process holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock, RunError> {
        use std::io::{Read, Seek, Write};
        let path = dir.join(LOCK_FILE);
        let io = |source| RunError::Results(ResultsError::Io { path: path.clone(), source });
        std::fs::create_dir_all(dir).map_err(io)?;
        let key = std::fs::canonicalize(dir).map_err(io)?;
        let mut held = held_locks().lock().unwrap_or_else(|p| p.into_inner());
        if let Some((_, count)) = held.get_mut(&key) {
            *count += 1;
            return Ok(RunLock { key });
        }
        let mut file =
            std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(io)?;
        let mut before = String::new();
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let _ = file.read_to_string(&mut before);
                let holder = before.trim();
                return Err(RunError::Locked {
                    path: path.clone(),
                    what: format!(
                        "another bench process{} is using this run directory; wait for it to end, or use another --out",
                        if holder.is_empty() { String::new() } else { format!(" (pid {holder})") }
                    ),
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
        }
        let _ = file.read_to_string(&mut before);
        if !before.trim().is_empty() && before.trim() != std::process::id().to_string() {
            tracing::info!(
                "{}: taking over the lock left by process {}, which has ended",
                path.display(),
                before.trim()
            );
        }
        file.set_len(0).map_err(io)?;
        file.seek(std::io::SeekFrom::Start(0)).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        held.insert(key.clone(), (file, 1));
        Ok(RunLock { key })
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let mut held = held_locks().lock().unwrap_or_else(|p| p.into_inner());
        if let Some((_, count)) = held.get_mut(&self.key) {
            *count -= 1;
            if *count == 0 {
                // Closing the file releases the lock.
                held.remove(&self.key);
            }
        }
    }
}

/// Builds a planner by its registry name.
pub type PlannerFactory<'a> = &'a dyn Fn(&str) -> Result<Box<dyn Planner>, PlannerError>;

/// How a work unit went.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum UnitStatus {
    /// Simulated now.
    Ran,
    /// Found complete in the run directory.
    Resumed,
}

/// The manifest's `planner_files`: each planner's name and the key of its files
/// ([`results::file_key`]).
fn planner_files(planners: &[String]) -> std::collections::BTreeMap<String, String> {
    planners.iter().map(|p| (p.clone(), results::file_key(p))).collect()
}

/// The manifest's `run_once`: for each planner that declares itself deterministic, with two
/// seeds or more, the seed it is simulated at and the seeds skipped (their results are that
/// seed's, [`RunManifest::results_seed`]).
fn run_once_of(spec: &RunSpec<'_>, once: &[String]) -> std::collections::BTreeMap<String, RunOnce> {
    let Some((&first, rest)) = spec.seeds.split_first() else { return Default::default() };
    if rest.is_empty() {
        return Default::default();
    }
    once.iter()
        .map(|p| (p.clone(), RunOnce { checked_seed: None, ran_seed: first, skipped_seeds: rest.to_vec() }))
        .collect()
}

/// The unit files ([`results::unit_files`]) that hold the results of (`planner`, `seed`) in the
/// run of `manifest` in `dir` ([`RunManifest::results_seed`]).
pub fn results_files(dir: &Path, manifest: &RunManifest, planner: &str, seed: u64) -> (PathBuf, PathBuf) {
    results::unit_files(dir, planner, manifest.results_seed(planner, seed))
}

/// The names of `planners` that declare themselves deterministic ([`Planner::deterministic`]).
pub fn declared_deterministic(planners: &[Box<dyn Planner>]) -> Vec<String> {
    planners.iter().filter(|p| p.deterministic()).map(|p| p.name().to_string()).collect()
}

fn manifest_of(spec: &RunSpec<'_>, once: &[String]) -> RunManifest {
    RunManifest {
        bench_version: env!("CARGO_PKG_VERSION").into(),
        checkpoints: spec.checkpoints.clone(),
        checksums: Default::default(),
        command: spec.command.clone(),
        merged_from: None,
        planner_files: planner_files(spec.planners),
        planners: spec.planners.to_vec(),
        run_once: run_once_of(spec, once),
        scene_block: spec.scene_block,
        scenes: SceneSetRecord {
            count: spec.scenes.len(),
            set: spec.set_name.clone(),
            set_hash: spec.set_hash.clone(),
        },
        seeds: spec.seeds.to_vec(),
        shard: spec.shard,
        simulator: SimulatorRecord::of(&spec.config),
    }
}

/// The first of the settings that must agree for two runs to share a directory or be merged
/// (scene set, simulator, scenes per unit) where `a` and `b` differ: its name and both values.
fn same_run_difference(a: &RunManifest, b: &RunManifest) -> Option<(&'static str, String, String)> {
    if a.scenes != b.scenes {
        return Some(("scenes", json_text(&a.scenes), json_text(&b.scenes)));
    }
    if a.simulator != b.simulator {
        return Some(("simulator", json_text(&a.simulator), json_text(&b.simulator)));
    }
    if a.scene_block != b.scene_block {
        return Some(("scene_block", a.scene_block.to_string(), b.scene_block.to_string()));
    }
    None
}

/// A manifest part as compact JSON, for messages.
fn json_text(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).expect("manifest parts serialise")
}

/// Checks that the run directory's manifest at `path`, if there is one, describes the same run as
/// `new` (this run's manifest), and returns it.
fn check_manifest(path: &Path, new: &RunManifest) -> Result<Option<RunManifest>, RunError> {
    let path = path.to_path_buf();
    if !path.exists() {
        return Ok(None);
    }
    let old = read_manifest_file(&path)?;
    if let Some((key, was, now)) = same_run_difference(&old, new) {
        return Err(RunError::Mismatch {
            path,
            what: format!("this directory holds a run with other {key} ({was} vs {now}); use another --out"),
        });
    }
    for (planner, key) in &new.planner_files {
        if let Some(before) = old.planner_files.get(planner).filter(|k| *k != key) {
            return Err(RunError::Mismatch {
                path,
                what: format!(
                    "this directory keeps the results of {planner} under another file key (\"{before}\" vs \"{key}\"); use another --out"
                ),
            });
        }
    }
    if let (Some(old_records), Some(new_records)) = (&old.checkpoints, &new.checkpoints) {
        for (planner, seeds) in new_records {
            for (seed, id) in seeds {
                if let Some(before) = old_records.get(planner).and_then(|s| s.get(seed)).filter(|b| *b != id) {
                    return Err(RunError::Mismatch {
                        path,
                        what: format!(
                            "this directory holds results of {planner} seed {seed} from another checkpoint ({} vs {}); use another --out",
                            json_text(before),
                            json_text(id)
                        ),
                    });
                }
            }
        }
    }
    Ok(Some(old))
}

fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<(), RunError> {
    let text = serde_json::to_string_pretty(v).expect("manifests and summaries serialise");
    scenarios::atomic::write(path, text.as_bytes())
        .map_err(|source| RunError::Results(ResultsError::Io { path: path.to_path_buf(), source }))
}

/// The manifest's `checksums`: the SHA-256 of every result file (block and unit files, keyed by
/// their path inside the run directory), recorded when the file is written and checked before it
/// is read again, so a damaged file is run again or refused, never read as numbers.
#[derive(Clone, Debug, Default)]
pub struct Checksums(std::collections::BTreeMap<String, String>);

impl Checksums {
    /// The checksums of a manifest (none in a manifest written before they were kept).
    pub fn of(manifest: &RunManifest) -> Checksums {
        Checksums(manifest.checksums.clone())
    }

    fn key(dir: &Path, path: &Path) -> String {
        let rel = path.strip_prefix(dir).unwrap_or(path);
        rel.components().map(|c| c.as_os_str().to_string_lossy()).collect::<Vec<_>>().join("/")
    }

    /// Records the checksum of `path` (a file inside `dir`) as it is now.
    pub fn record(&mut self, dir: &Path, path: &Path) -> Result<(), ResultsError> {
        let sha = results::file_sha256(path)?;
        self.0.insert(Checksums::key(dir, path), sha);
        Ok(())
    }

    /// Records the checksums of a unit's (scenes, frames) files, as [`results::block_files`] and
    /// [`results::unit_files`] name them.
    pub fn record_files(&mut self, dir: &Path, (scenes, frames): &(PathBuf, PathBuf)) -> Result<(), ResultsError> {
        self.record(dir, frames)?;
        self.record(dir, scenes)
    }

    /// Checks that `path` is the file that was written: an error names the file and says why not.
    pub fn verify(&self, dir: &Path, path: &Path) -> Result<(), ResultsError> {
        let invalid = |what: String| ResultsError::Invalid { path: path.to_path_buf(), what };
        let Some(want) = self.0.get(&Checksums::key(dir, path)) else {
            return Err(invalid(
                "no checksum in the run's manifest: not written by this run (or written before checksums were kept)"
                    .into(),
            ));
        };
        let got = results::file_sha256(path)?;
        if &got != want {
            return Err(invalid(format!("damaged: its SHA-256 is {got}, but {want} was recorded when it was written")));
        }
        Ok(())
    }
}

/// Loads a finished work unit if its files exist, match their recorded checksums and hold the
/// block's scenes.
fn load_block(
    dir: &Path,
    sums: &Checksums,
    scenes: &[Scene],
    planner: &str,
    seed: u64,
    block: Block,
) -> Option<Vec<SceneRow>> {
    let (scenes_file, frames_file) = results::block_files(dir, planner, seed, block);
    if !scenes_file.exists() || !frames_file.exists() {
        return None;
    }
    for f in [&scenes_file, &frames_file] {
        if let Err(e) = sums.verify(dir, f) {
            tracing::warn!("{e}; running the unit again");
            return None;
        }
    }
    match results::read_scenes(&scenes_file) {
        Ok(rows)
            if rows.len() == block.end - block.first
                && rows.iter().zip(&scenes[block.first..block.end]).all(|(r, s)| r.scene_id == s.id) =>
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

/// The seeds `planner` is simulated at: the first only for a planner of `once` (the
/// deterministic ones, [`declared_deterministic`]), else all of `spec`'s.
fn simulated_seeds<'a>(spec: &RunSpec<'a>, once: &[String], planner: &str) -> &'a [u64] {
    if once.iter().any(|p| p == planner) {
        &spec.seeds[..spec.seeds.len().min(1)]
    } else {
        spec.seeds
    }
}

/// The work units of `spec` this process runs (its shard's), in run order. A planner of `once`
/// (the deterministic ones, [`declared_deterministic`]) runs at the first seed only.
pub fn planned_units(spec: &RunSpec<'_>, once: &[String]) -> Vec<(String, u64, Block)> {
    let blocks = shard::blocks(spec.scenes.len(), spec.scene_block);
    let mut out = Vec::new();
    for name in spec.planners {
        for &seed in simulated_seeds(spec, once, name) {
            for &block in &blocks {
                let unit = WorkUnit { planner: name, seed, block };
                if spec.shard.is_none_or(|s| s.contains(&unit.key())) {
                    out.push((name.clone(), seed, block));
                }
            }
        }
    }
    out
}

/// Runs (or resumes) the work units of `spec` (its shard's, when it has one). `make` builds a
/// planner by name; `on_unit` is told about each unit as it starts (planner, seed, status) and
/// `progress` the scene-frames done so far in this call. Each (planner, seed) whose blocks are all
/// in the directory is assembled into its unit files; when every one is, `summary.json` is
/// written and returned, else `None` (a shard: `bench merge` puts the shards together).
///
/// A planner that declares itself deterministic runs at the first seed only; the manifest's
/// `run_once` records the seeds skipped. Before its first block is written, that block is also
/// simulated at the second seed, and a difference is [`RunError::NotDeterministic`]; the
/// manifest records the check (`checked_seed`), so a resumed run does it only where it was not
/// done.
pub fn run(
    spec: &RunSpec<'_>,
    make: PlannerFactory<'_>,
    mut on_unit: impl FnMut(&str, u64, &UnitStatus),
    mut progress: impl FnMut(usize),
) -> Result<Option<RunSummary>, RunError> {
    // Build every planner first, so an unknown or unavailable one fails before anything is
    // written or simulated.
    let mut planners: Vec<Box<dyn Planner>> = spec.planners.iter().map(|n| make(n)).collect::<Result<_, _>>()?;
    let once = declared_deterministic(&planners);
    let _lock = RunLock::acquire(spec.dir)?;
    let manifest_path = spec.dir.join("manifest.json");
    let mut manifest = manifest_of(spec, &once);
    // The checksums of the files already in the directory, and the determinism checks done,
    // carry over to the new manifest.
    let old = check_manifest(&manifest_path, &manifest)?;
    let mut sums = old.as_ref().map(Checksums::of).unwrap_or_default();
    if let Some(old) = &old {
        for (name, entry) in &mut manifest.run_once {
            if let Some(checked) = old.run_once.get(name).and_then(|o| o.checked_seed) {
                entry.checked_seed = Some(checked);
            }
        }
    }
    let write_manifest = |manifest: &mut RunManifest, sums: &Checksums| {
        manifest.checksums = sums.0.clone();
        write_json(&manifest_path, manifest)
    };
    write_manifest(&mut manifest, &sums)?;
    let mut done = 0usize;
    // Units known complete in the directory: this process's, checked or written just now.
    let mut present = std::collections::HashSet::new();
    for (name, seed, block) in planned_units(spec, &once) {
        let k = spec.planners.iter().position(|p| *p == name).expect("planned from the list");
        let indexed: Vec<(usize, &Scene)> = (block.first..block.end).map(|i| (i, &spec.scenes[i])).collect();
        // The determinism check of a run-once planner, on its first block, where not yet done.
        let check = manifest
            .run_once
            .get(&name)
            .filter(|o| block.first == 0 && o.checked_seed.is_none())
            .and_then(|o| o.skipped_seeds.first().copied());
        let checked = |planner: &mut dyn Planner, rows: Vec<SceneRow>, manifest: &mut RunManifest| {
            let Some(other) = check else { return Ok(()) };
            let again = results::rows_of(&simulate(planner, &indexed, other, &spec.config, |_| {}));
            if let Some((r, _)) = rows.iter().zip(&again).find(|(a, b)| !crate::summary::same_results(a, b)) {
                return Err(RunError::NotDeterministic {
                    planner: name.clone(),
                    first: seed,
                    seed: other,
                    scene: r.scene_id.clone(),
                });
            }
            if let Some(entry) = manifest.run_once.get_mut(&name) {
                entry.checked_seed = Some(other);
            }
            Ok(())
        };
        if let Some(rows) = load_block(spec.dir, &sums, spec.scenes, &name, seed, block) {
            on_unit(&name, seed, &UnitStatus::Resumed);
            checked(planners[k].as_mut(), rows, &mut manifest)?;
        } else {
            on_unit(&name, seed, &UnitStatus::Ran);
            let runs = simulate(planners[k].as_mut(), &indexed, seed, &spec.config, |n| progress(done + n));
            checked(planners[k].as_mut(), results::rows_of(&runs), &mut manifest)?;
            results::write_block(spec.dir, &name, seed, block, &runs)?;
            sums.record_files(spec.dir, &results::block_files(spec.dir, &name, seed, block))?;
            write_manifest(&mut manifest, &sums)?;
        }
        present.insert((name.clone(), seed, block));
        done += spec.scenes[block.first..block.end].iter().map(|s| s.frames.len().saturating_sub(1)).sum::<usize>();
        progress(done);
    }
    let blocks = shard::blocks(spec.scenes.len(), spec.scene_block);
    let mut complete = true;
    for name in spec.planners {
        for &seed in simulated_seeds(spec, &once, name) {
            // Blocks of other shards are validated here; this process's are known already.
            let have = |b: &Block| {
                present.contains(&(name.clone(), seed, *b))
                    || load_block(spec.dir, &sums, spec.scenes, name, seed, *b).is_some()
            };
            if blocks.iter().all(have) {
                results::assemble_unit(spec.dir, name, seed, &blocks)?;
                sums.record_files(spec.dir, &results::unit_files(spec.dir, name, seed))?;
            } else {
                complete = false;
            }
        }
    }
    write_manifest(&mut manifest, &sums)?;
    if complete {
        summarise_dir(spec.dir).map(Some)
    } else {
        Ok(None)
    }
}

/// Combines run directories (shards of one run, or runs of the same scene set and simulator
/// with other planners or seeds) into `out`, then assembles and summarises it; `command` goes
/// into the manifest. Every work unit must be present in some input; a unit found in several
/// inputs must have identical files. Merging the same inputs again gives the same files.
pub fn merge(inputs: &[PathBuf], out: &Path, command: Vec<String>) -> Result<RunSummary, RunError> {
    let first = inputs.first().ok_or_else(|| RunError::Mismatch {
        path: out.to_path_buf(),
        what: "nothing to merge: name at least one run directory".into(),
    })?;
    let base = read_manifest(first)?;
    let _lock = RunLock::acquire(out)?;
    let (mut planners, mut seeds) = (Vec::<String>::new(), Vec::<u64>::new());
    let mut run_once = std::collections::BTreeMap::new();
    for dir in inputs {
        let m = read_manifest(dir)?;
        merge_run_once(&mut run_once, &m.run_once);
        if let Some((key, this, other)) = same_run_difference(&m, &base) {
            return Err(RunError::Mismatch {
                path: dir.join("manifest.json"),
                what: format!("{key} differs from {} ({this} vs {other})", first.display()),
            });
        }
        for name in m.planners {
            if !planners.contains(&name) {
                planners.push(name);
            }
        }
        seeds.extend(m.seeds);
    }
    seeds.sort_unstable();
    seeds.dedup();
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RunError::Results(ResultsError::Io { path, source })
    };
    let out_blocks = out.join("blocks");
    std::fs::create_dir_all(&out_blocks).map_err(io(&out_blocks))?;
    let mut sums = Checksums::default();
    for dir in inputs {
        let input_sums = Checksums::of(&read_manifest(dir)?);
        let from = dir.join("blocks");
        let Ok(entries) = std::fs::read_dir(&from) else { continue };
        let mut names: Vec<_> = entries.flatten().map(|e| e.file_name()).collect();
        names.sort();
        for name in names.into_iter().filter(|n| n.to_string_lossy().ends_with(".parquet")) {
            let (src, dst) = (from.join(&name), out_blocks.join(&name));
            // A damaged block is refused here, where it can still be told which shard to rerun.
            input_sums.verify(dir, &src)?;
            let bytes = std::fs::read(&src).map_err(io(&src))?;
            match std::fs::read(&dst) {
                Ok(existing) if existing == bytes => {}
                Ok(_) => {
                    return Err(RunError::Mismatch {
                        path: src,
                        what: format!("differs from the same work unit in another input ({})", dst.display()),
                    })
                }
                Err(_) => scenarios::atomic::write(&dst, &bytes).map_err(io(&dst))?,
            }
            sums.record(out, &dst)?;
        }
    }
    let blocks = shard::blocks(base.scenes.count, base.scene_block);
    let mut manifest = RunManifest {
        planner_files: planner_files(&planners),
        planners,
        seeds,
        run_once,
        shard: None,
        command,
        merged_from: Some(inputs.iter().map(|p| p.display().to_string()).collect()),
        ..base
    };
    let mut missing = Vec::new();
    for name in &manifest.planners {
        for seed in manifest.seeds.iter().copied().filter(|&s| manifest.results_seed(name, s) == s) {
            let lacking: Vec<Block> =
                blocks.iter().copied().filter(|b| !results::block_files(out, name, seed, *b).0.exists()).collect();
            if lacking.is_empty() {
                results::assemble_unit(out, name, seed, &blocks)?;
                sums.record_files(out, &results::unit_files(out, name, seed))?;
            } else {
                missing.extend(lacking.iter().map(|b| format!("{name} seed {seed} scenes {}-{}", b.first, b.end)));
            }
        }
    }
    manifest.checksums = sums.0;
    write_json(&out.join("manifest.json"), &manifest)?;
    if !missing.is_empty() {
        return Err(RunError::Mismatch {
            path: out.to_path_buf(),
            what: format!(
                "{} work unit(s) are in none of the inputs, e.g. {}; run their shards, then merge again",
                missing.len(),
                missing[..missing.len().min(3)].join(", ")
            ),
        });
    }
    summarise_dir(out)
}

/// Adds the `run_once` entries of one input's manifest to those of a merge: the first input's
/// simulated seed, the union of the skipped seeds, and a determinism check done in any input.
fn merge_run_once(
    into: &mut std::collections::BTreeMap<String, RunOnce>,
    from: &std::collections::BTreeMap<String, RunOnce>,
) {
    for (planner, entry) in from {
        let merged = into.entry(planner.clone()).or_insert_with(|| entry.clone());
        let mut skipped: Vec<u64> = merged.skipped_seeds.iter().chain(&entry.skipped_seeds).copied().collect();
        skipped.sort_unstable();
        skipped.dedup();
        merged.skipped_seeds = skipped;
        merged.checked_seed = merged.checked_seed.or(entry.checked_seed);
    }
}

fn summary_of(run: &FinishedRun, failures: Vec<String>) -> RunSummary {
    RunSummary {
        deterministic_planners: run.deterministic.clone(),
        keys: KEYS.iter().map(|(k, d)| (k.to_string(), d.to_string())).collect(),
        manifest: run.manifest.clone(),
        planner_failures: failures,
        planners: planners_summary(&run.planners, &run.units, &run.deterministic),
    }
}

/// Reads one of a run directory's JSON documents (`what`: `manifest`, `summary`); an error names
/// the file and what is wrong in it.
fn read_document<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T, RunError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| RunError::Results(ResultsError::Io { path: path.to_path_buf(), source }))?;
    serde_json::from_str(&text)
        .map_err(|e| RunError::Mismatch { path: path.to_path_buf(), what: format!("unreadable {what}: {e}") })
}

fn read_manifest_file(path: &Path) -> Result<RunManifest, RunError> {
    read_document(path, "manifest")
}

/// The manifest of the run in `dir`.
pub fn read_manifest(dir: &Path) -> Result<RunManifest, RunError> {
    read_manifest_file(&dir.join("manifest.json"))
}

/// The `summary.json` of the run in `dir` (as the last `bench run` or `bench report` wrote it).
pub fn read_summary(dir: &Path) -> Result<RunSummary, RunError> {
    read_document(&dir.join("summary.json"), "summary")
}

/// The unit rows of a finished run in `dir`, checked against the manifest's checksums: the
/// manifest, its planners and seeds in table order, and (planner, seed, rows) for each unit in
/// that order. Every unit must be complete.
pub fn read_units(dir: &Path) -> Result<FinishedRun, RunError> {
    let manifest = read_manifest(dir)?;
    let (planners, seeds) = (manifest.planners.clone(), manifest.seeds.clone());
    let sums = Checksums::of(&manifest);
    let mut units = Vec::new();
    for name in &planners {
        for &seed in &seeds {
            let ran = manifest.results_seed(name, seed);
            let (scenes_file, _) = results::unit_files(dir, name, ran);
            if !scenes_file.exists() {
                return Err(RunError::Mismatch {
                    path: scenes_file,
                    what: format!(
                        "unit {name} seed {ran} is not finished; run the same `bench run` again to resume it"
                    ),
                });
            }
            sums.verify(dir, &scenes_file)?;
            units.push((name.clone(), seed, results::read_scenes(&scenes_file)?));
        }
    }
    let deterministic = crate::summary::deterministic_planners(&planners, &units);
    Ok(FinishedRun { manifest, planners, seeds, units, deterministic })
}

/// What [`read_units`] reads.
pub struct FinishedRun {
    /// The run's manifest.
    pub manifest: RunManifest,
    /// Planner names in table order.
    pub planners: Vec<String>,
    /// Seeds in order.
    pub seeds: Vec<u64>,
    /// (planner, seed, scene rows) per unit, planners in table order, then seeds.
    pub units: Vec<(String, u64, Vec<SceneRow>)>,
    /// The planners whose seeds gave identical results ([`crate::summary::identical_seeds`]).
    pub deterministic: Vec<String>,
}

impl FinishedRun {
    /// The rows of `planner` at `seed`.
    pub fn rows(&self, planner: &str, seed: u64) -> Option<&[SceneRow]> {
        self.units.iter().find(|u| u.0 == planner && u.1 == seed).map(|u| u.2.as_slice())
    }
}

/// Rewrites `DIR/summary.json` from the manifest and the unit files of a finished run (what
/// `bench report` does before it draws tables), and returns it. Every unit must be complete.
pub fn summarise_dir(dir: &Path) -> Result<RunSummary, RunError> {
    summarise_run(dir).map(|(summary, _)| summary)
}

/// [`summarise_dir`], also returning the rows it read (for reports that need them, so the unit
/// files are read once).
pub fn summarise_run(dir: &Path) -> Result<(RunSummary, FinishedRun), RunError> {
    let run = read_units(dir)?;
    let mut failures = Vec::new();
    for (name, seed, rows) in &run.units {
        for r in rows.iter().filter(|r| r.error.is_some()) {
            failures.push(format!("{name} seed {seed} scene {}: {}", r.scene_id, r.error.as_deref().unwrap_or("")));
        }
    }
    let summary = summary_of(&run, failures);
    write_json(&dir.join("summary.json"), &summary)?;
    Ok((summary, run))
}
