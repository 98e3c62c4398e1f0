//! `bench`: the command line of the benchmark harness. Parses flags and wires the crates
//! together; the work itself lives in `scenarios`, `reports` and (as they land) `harness` and
//! `planners`.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use scenarios::generated::Split;
use scenarios::{set, stats, store, SceneSet};

/// Closed-loop benchmark harness for driving planners.
#[derive(Parser, Debug)]
#[command(name = "bench", version, about, long_about = None)]
struct Cli {
    /// Worker threads (default: all cores). Results never depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// Folder for cached generated scenes (default: $BENCH_CACHE_DIR, else ~/.cache/bench).
    #[arg(long, global = true)]
    cache_dir: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Make, describe, store and look at scene sets.
    #[command(subcommand)]
    Scenes(ScenesCommand),
    /// Run planners in closed loop over a scene set and seeds; write per-unit results and summary.json.
    Run(RunArgs),
    /// Score a given ego trajectory on one scene with the metrics of a run.
    Score(ScoreArgs),
    /// Write the report of a finished run: summary.json, tables (md, tex, csv), plots.
    Report(ReportArgs),
    /// Write the worst units of a run as a Rerun recording (DIR/worst.rrd), and as MCAP.
    Replay(ReplayArgs),
    /// Combine run directories (the shards of a run) into one, then report it.
    Merge(MergeArgs),
    /// Train learned planners (BC-perturb, BPTT, PPO, SAC, SAC-ExKL, SAC-ImKL) and write their checkpoints.
    Train(TrainArgs),
    /// Write a checkpoint as a TorchScript module (runs again as `--planners torchscript:FILE`).
    Export(ExportModelArgs),
    /// Sweep an RL coefficient: train and run each point on a scene set; `bench report DIR` plots it.
    Sweep(SweepArgs),
    /// Measure closed-loop throughput on the held-out set: simulation, + observations, + backbone.
    Perf(PerfArgs),
}

#[derive(Args, Debug)]
struct PerfArgs {
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Scene set (the workload): `heldout` by default.
    #[arg(long, default_value = "heldout")]
    scenes: String,
    /// Use only the first N scenes of the set.
    #[arg(long)]
    count: Option<usize>,
    /// Layers to measure, separated by commas: `sim`, `reactive`, `obs`, `inference` (all by
    /// default).
    #[arg(long, value_delimiter = ',', default_value = "sim,reactive,obs,inference")]
    layers: Vec<String>,
    /// Fewest passes per layer (a long steady load for a profiler such as `perf record`).
    #[arg(long, default_value_t = 3)]
    passes: usize,
}

#[derive(Args, Debug)]
struct SweepArgs {
    /// The planner: `sac-imkl` (coefficients --w-kl, --w-entropy) or `sac-exkl` (--kl).
    #[arg(long)]
    planner: String,
    /// SAC-ImKL's w_KL values, separated by commas.
    #[arg(long, value_delimiter = ',')]
    w_kl: Vec<f64>,
    /// SAC-ImKL's w_H (entropy) values, separated by commas.
    #[arg(long, value_delimiter = ',')]
    w_entropy: Vec<f64>,
    /// SAC-ExKL's KL weights α, separated by commas.
    #[arg(long, value_delimiter = ',')]
    kl: Vec<f64>,
    /// Number of seeds (0, 1, …, N−1).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Scene set each point is evaluated on.
    #[arg(long, default_value = "heldout")]
    scenes: String,
    /// Use only the first N scenes of the set.
    #[arg(long)]
    count: Option<usize>,
    /// Sweep directory: `points/` (one run per point), `sweep.json`, then the report.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
}

#[derive(Args, Debug)]
struct ExportModelArgs {
    /// The planner: `bc-perturb` or `bptt`.
    #[arg(long)]
    planner: String,
    /// The seed of the checkpoint.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output file (`.pt`).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
}

/// Where learned planners come from, shared by `bench run` and `bench train`.
#[derive(Args, Debug, Clone)]
struct ModelArgs {
    /// Training profile: `smoke` (seconds, for tests), `cpu` (fits 2 cores) or `paper` (GPU sizes).
    #[arg(long, default_value = "cpu")]
    profile: String,
    /// Checkpoint folder.
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// libtorch device: `cpu`, `cuda` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    device: String,
}

#[derive(Args, Debug)]
struct TrainArgs {
    /// Planners to train, separated by commas: `bc-perturb`, `bptt`, `ppo`, `sac`, `sac-exkl`,
    /// `sac-imkl` (or `all` for the six).
    #[arg(long)]
    planner: String,
    /// Seeds, separated by commas (e.g. `0,1,2`).
    #[arg(long, default_value = "0,1,2")]
    seeds: String,
    /// Train again even where a matching checkpoint exists.
    #[arg(long)]
    force: bool,
    /// Train only shard I of N of the (planner, seed) jobs, by the same stable hash as `bench run`.
    #[arg(long)]
    shard: Option<String>,
    /// The RL planners' training episodes: other agents replayed (`log`) or reactive
    /// (`reactive`: the profile `PROFILE+agents=reactive`, whose RL checkpoints are its own).
    #[arg(long, default_value = "log", value_parser = ["log", "reactive"])]
    agents: String,
    #[command(flatten)]
    model: ModelArgs,
}

#[derive(Args, Debug)]
struct ReplayArgs {
    /// The run directory (`bench run --out`).
    dir: PathBuf,
    /// How many (planner, seed, scene) units, worst first: by failure events, then colliding
    /// frames, then the largest distance to the logged path.
    #[arg(long, default_value_t = 5)]
    worst: usize,
    /// Also write the units as MCAP for Foxglove to this file.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Open the recording in the Rerun viewer (the `rerun` command, version 0.36.3).
    #[arg(long)]
    spawn: bool,
}

#[derive(Args, Debug)]
struct ReportArgs {
    /// The run directory (`bench run --out`).
    dir: PathBuf,
    /// The planner every other is compared with in compare.md (default: bc-perturb where it ran, else idm).
    #[arg(long)]
    reference: Option<String>,
    /// A claims file to check in claims.md instead of the SoftCTRL paper's (format: docs/reports.md).
    #[arg(long)]
    claims: Option<PathBuf>,
}

/// `bench run --kinematics` when not given (and the kinematics of every `bench sweep` run).
const DEFAULT_KINEMATICS: &str = "default";
/// `bench run --step-budget-s` when not given (and the budget of every `bench sweep` run), s.
const DEFAULT_STEP_BUDGET_S: f64 = 10.0;

#[derive(Args, Debug)]
struct RunArgs {
    /// Planners: names separated by commas, `baselines`, or `all` (the six learned planners).
    #[arg(long)]
    planners: String,
    /// Number of seeds (0, 1, …, N−1).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Scene set: `heldout`, `train`, an MCAP scene file, or a real log as `l5kit:DIR`, `waymo:FILE` or `av2:DIR`.
    #[arg(long, default_value = "heldout")]
    scenes: String,
    /// Use only the first N scenes of the set.
    #[arg(long)]
    count: Option<usize>,
    /// Run directory (created; a rerun resumes it).
    #[arg(long)]
    out: PathBuf,
    /// Kinematic limits: `default` (45°/s, 6 m/s²) or `l5kit` (its per-step bounds, 60 m/s²).
    #[arg(long, default_value = DEFAULT_KINEMATICS)]
    kinematics: String,
    /// Longest a planner may take for one lockstep call, s.
    #[arg(long, default_value_t = DEFAULT_STEP_BUDGET_S)]
    step_budget_s: f64,
    /// Show planners the route and goal (`on`, as nuPlan and Waymax do) or hide them (`off`, the
    /// paper's input, for an ablation row; a run directory holds one or the other).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    route: String,
    /// The other agents: `log` (replayed, the paper's setting) or `reactive` (moving vehicles
    /// follow their logged path with an IDM that slows them for the ego and each other, as
    /// nuPlan's reactive agents; a run directory holds one or the other).
    #[arg(long, default_value = "log", value_parser = ["log", "reactive"])]
    agents: String,
    /// Scenes per work unit (a unit is a planner, a seed and a block of this many scenes).
    #[arg(long, default_value_t = harness::shard::DEFAULT_SCENE_BLOCK)]
    scene_block: usize,
    /// Run only shard I of N of the work units (`bench merge` combines the shards).
    #[arg(long, conflicts_with = "shards")]
    shard: Option<String>,
    /// Run one of N shards, its index from SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX.
    #[arg(long)]
    shards: Option<usize>,
    #[command(flatten)]
    model: ModelArgs,
}

#[derive(Args, Debug)]
struct MergeArgs {
    /// Run directories to combine: shards of one run, or runs of the same scene set and simulator.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// The merged run directory (then reported as usual).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct ScoreArgs {
    /// Scene set: `heldout`, `train`, an MCAP scene file, or a real log as `l5kit:DIR`, `waymo:FILE` or `av2:DIR`.
    #[arg(long, default_value = "heldout")]
    scenes: String,
    /// Scene index within the set.
    #[arg(long)]
    scene: usize,
    /// JSON file `{"x": [...], "y": [...], "yaw": [...]}`: world poses, one per frame from frame 0.
    #[arg(long)]
    trajectory: PathBuf,
    /// Print JSON (the only output format for now).
    #[arg(long)]
    json: bool,
    /// The other agents the trajectory is scored against: `log` or `reactive` (rebuilt from the
    /// scene and the trajectory, as `bench run --agents reactive` simulates them).
    #[arg(long, default_value = "log", value_parser = ["log", "reactive"])]
    agents: String,
}

#[derive(Subcommand, Debug)]
enum ScenesCommand {
    /// Generate a split of the embedded urban world (train scenes go to the on-disk cache).
    Generate(GenerateArgs),
    /// Describe a scene set: frames, agents, ego speed and acceleration, events, set hash.
    Stats(StatsArgs),
    /// Write a scene set to an MCAP file.
    Export(ExportArgs),
    /// Convert a real log (`--format l5kit|waymo|av2 --input PATH`) into an MCAP scene file.
    Import(ExportArgs),
    /// Draw one scene from above as SVG: lanes, crosswalks, agents, the logged ego path.
    Render(RenderArgs),
}

/// Which scene set: a generated split or an MCAP file.
#[derive(Args, Debug, Clone)]
struct SetArgs {
    /// Generated split: `heldout` (100 scenes) or `train` (16,000 by default).
    #[arg(long, conflicts_with = "input")]
    set: Option<Split>,
    /// Number of scenes of the split, from index 0 (default: the split's size).
    #[arg(long, requires = "set")]
    count: Option<usize>,
    /// A stored set: an MCAP scene file written by `bench scenes export`, or a real log as
    /// `FORMAT:PATH` (`l5kit:DIR`, `waymo:FILE`, `av2:DIR`).
    #[arg(long)]
    input: Option<PathBuf>,
    /// Format of `--input` when it is a real log: `l5kit`, `waymo` or `av2` (same as
    /// `--input FORMAT:PATH`).
    #[arg(long, requires = "input")]
    format: Option<String>,
    /// l5kit only: the `semantic_map.pb` to use (else looked up beside the zarr or in the
    /// dataset root).
    #[arg(long, requires = "meta")]
    map: Option<PathBuf>,
    /// l5kit only: the `meta.json` holding `world_to_ecef`, with `--map`.
    #[arg(long, requires = "map")]
    meta: Option<PathBuf>,
    /// Generate train scenes afresh instead of reading or filling the cache.
    #[arg(long)]
    no_cache: bool,
}

#[derive(Args, Debug)]
struct GenerateArgs {
    #[command(flatten)]
    set: SetArgs,
}

#[derive(Args, Debug)]
struct StatsArgs {
    #[command(flatten)]
    set: SetArgs,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct ExportArgs {
    #[command(flatten)]
    set: SetArgs,
    /// Output file (`.mcap`).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct RenderArgs {
    #[command(flatten)]
    set: SetArgs,
    /// Scene index within the set.
    #[arg(long, default_value_t = 0)]
    index: usize,
    /// Frame whose agents are drawn.
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// Half-size of the view around the ego, m.
    #[arg(long, default_value_t = 80.0)]
    half_view_m: f64,
    /// Output file (`.svg`).
    #[arg(long)]
    out: PathBuf,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_env("BENCH_LOG").unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
    keep_freed_memory();
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("setting up the thread pool")?;
    }
    learned::set_torch_threads(cli.threads);
    let cache = cli.cache_dir.clone().unwrap_or_else(set::default_cache_dir);
    match cli.command {
        Command::Scenes(cmd) => scenes(cmd, cache),
        Command::Run(args) => run(args, cache),
        Command::Score(args) => score(args, cache),
        Command::Report(args) => report_with(
            &args.dir,
            &reports::ReportOptions { reference: args.reference.clone(), claims: args.claims.clone() },
        ),
        Command::Replay(args) => replay(args),
        Command::Merge(args) => merge(args),
        Command::Train(args) => train(args, cache),
        Command::Export(args) => export_model(args),
        Command::Sweep(args) => sweep(args, cache),
        Command::Perf(args) => perf(args, cache),
    }
}

/// Has glibc's allocator keep large freed blocks for reuse instead of mapping each one afresh.
/// libtorch allocates and frees tensors of tens of MB on every forward pass at batch 100; by
/// default glibc maps each (they are above its largest mmap threshold, 32 MB) and unmaps it on
/// free, so every pass faults in and zeroes new pages. Kept in the heap, the learned planners'
/// evaluation of 3 seeds × 100 held-out scenes takes 22 % less time here, for the same numbers
/// (`docs/perf.md`). Elsewhere than glibc the allocator keeps its defaults.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        unsafe extern "C" {
            fn mallopt(param: std::ffi::c_int, value: std::ffi::c_int) -> std::ffi::c_int;
        }
        const M_TRIM_THRESHOLD: std::ffi::c_int = -1;
        const M_MMAP_MAX: std::ffi::c_int = -4;
        // SAFETY: mallopt only changes the allocator's settings and is safe to call at any time;
        // it returns 1 on success.
        let ok = unsafe { mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, std::ffi::c_int::MAX) == 1 };
        if !ok {
            tracing::warn!("could not set glibc's allocator to keep freed memory; large tensors are mapped afresh");
        }
    }
}

/// A scene set named on the command line of `run` and `score`.
/// A scene set named on the command line: `heldout`, `train` (cached under `cache` when given:
/// train scenes are worth keeping, the held-out set is made in a few seconds) or a source.
fn named_set(name: &str, count: Option<usize>, cache: Option<PathBuf>) -> Result<SceneSet> {
    Ok(match name {
        "heldout" | "train" => {
            let split: Split = name.parse().map_err(anyhow::Error::msg)?;
            let s = SceneSet::generated(split, count);
            match cache {
                Some(dir) if split == Split::Train => s.with_cache(dir),
                _ => s,
            }
        }
        source => {
            if count.is_some() {
                bail!("--count applies to generated sets only");
            }
            SceneSet::from_source(&absolute_source(source)?)
        }
    })
}

/// A scene source with its path made absolute (`l5kit:data/x` → `l5kit:/home/me/data/x`), so a
/// run's manifest names the scenes wherever `bench report` or `bench replay` is started from.
fn absolute_source(source: &str) -> Result<String> {
    let absolute = |p: &str| -> Result<String> {
        Ok(std::path::absolute(p).with_context(|| format!("resolving the scene path {p}"))?.display().to_string())
    };
    match source.split_once(':') {
        Some((format @ ("l5kit" | "lyft" | "waymo" | "av2"), path)) => Ok(format!("{format}:{}", absolute(path)?)),
        _ => absolute(source),
    }
}

fn run(a: RunArgs, cache: PathBuf) -> Result<()> {
    let names = planners::expand(&a.planners)?;
    if names.is_empty() {
        bail!("--planners names no planner");
    }
    if a.seeds == 0 {
        bail!("--seeds 0 runs nothing: give the number of seeds, 1 or more (seeds 0 … N−1)");
    }
    let step_budget = planners::exec::wait_from_secs("--step-budget-s", a.step_budget_s).map_err(anyhow::Error::msg)?;
    let registry = registry(&a.model, step_budget)?;
    // Fail on a planner that cannot be built before loading scenes.
    let built = names.iter().map(|n| registry.create(n)).collect::<Result<Vec<_>, _>>()?;
    let run_once = harness::experiment::declared_deterministic(&built);
    drop(built);
    let limits = match a.kinematics.as_str() {
        "default" => harness::kinematics::KinematicLimits::DEFAULT,
        "l5kit" => harness::kinematics::KinematicLimits::L5KIT_PARITY,
        other => bail!("unknown --kinematics `{other}` (expected `default` or `l5kit`)"),
    };
    let set = named_set(&a.scenes, a.count, Some(cache.clone()))?;
    let scenes = set.load_all()?;
    if scenes.is_empty() {
        bail!("the scene set {} is empty", set.name());
    }
    let seeds: Vec<u64> = (0..a.seeds).collect();
    // Learned planners use the checkpoints of each seed; missing or stale ones are trained first.
    let learned: Vec<learned::Method> = names.iter().filter_map(|n| learned::Method::from_name(n)).collect();
    let mut checkpoints = serde_json::Map::new();
    if !learned.is_empty() {
        let profile = learned::Profile::named(&a.model.profile)?;
        if profile.route != (a.route == "on") {
            eprintln!(
                "warning: the {} profile trains {} the route, and this run {} it; for checkpoints trained as they run, use {}",
                profile.name,
                if profile.route { "with" } else { "without" },
                if a.route == "on" { "shows" } else { "hides" },
                if profile.route {
                    format!("--profile {}+{}", profile.name, learned::profile::ROUTE_OFF)
                } else {
                    "--route off".to_string()
                }
            );
        }
        let mut jobs = Vec::new();
        for &m in &learned {
            for &seed in &seeds {
                if let Err(why) = learned::checkpoint::status(&a.model.models, m, &profile, seed) {
                    println!("{} seed {seed} ({} profile): {why}; training it first", m.name(), profile.name);
                    jobs.push((m, seed));
                }
            }
        }
        // A planner that starts from BC-perturb goes stale when that BC-perturb is trained again.
        for seed in jobs.iter().filter(|j| j.0 == learned::Method::BcPerturb).map(|j| j.1).collect::<Vec<_>>() {
            for &m in learned.iter().filter(|m| m.starts_from_bc(&profile)) {
                if !jobs.contains(&(m, seed)) {
                    jobs.push((m, seed));
                }
            }
        }
        train_jobs(&jobs, &profile, &a.model, &cache)?;
        // The run records which checkpoints it ran, and keeps their manifests (loss curves) for
        // the report.
        let training = a.out.join("training");
        std::fs::create_dir_all(&training).with_context(|| format!("creating {}", training.display()))?;
        for &m in &learned {
            let mut per_seed = serde_json::Map::new();
            for &seed in &seeds {
                let manifest = learned::checkpoint::read_manifest(&a.model.models, m.name(), &profile.name, seed)?
                    .context("a checkpoint just trained or checked is missing")?;
                per_seed.insert(
                    seed.to_string(),
                    serde_json::json!({
                        "profile": manifest.profile,
                        "steps": manifest.steps,
                        "config_hash": manifest.config_hash,
                        "weights_sha256": manifest.weights_sha256,
                    }),
                );
                let (_, json) = learned::checkpoint::paths(&a.model.models, m.name(), &profile.name, seed);
                let copy = training.join(json.file_name().expect("a file name"));
                std::fs::copy(&json, &copy)
                    .with_context(|| format!("copying {} to {}", json.display(), copy.display()))?;
            }
            checkpoints.insert(m.name().to_string(), serde_json::Value::Object(per_seed));
        }
    }
    // A TorchScript planner is its module file: the run records the file's SHA-256, so results of
    // a file changed under the same name are refused rather than mixed.
    for n in names.iter().filter(|n| n.starts_with(learned::torchscript::PREFIX)) {
        let path = Path::new(&n[learned::torchscript::PREFIX.len()..]);
        let sha = harness::results::file_sha256(path)?;
        let per_seed: serde_json::Map<String, serde_json::Value> =
            seeds.iter().map(|s| (s.to_string(), serde_json::json!({ "module_sha256": sha }))).collect();
        checkpoints.insert(n.clone(), serde_json::Value::Object(per_seed));
    }
    let spec = harness::experiment::RunSpec {
        dir: &a.out,
        set_name: set.name(),
        set_hash: stats::set_hash(&scenes),
        scenes: &scenes,
        planners: &names,
        seeds: &seeds,
        config: harness::runner::SimConfig {
            limits,
            step_budget,
            route: a.route == "on",
            agents: harness::agents::AgentMode::parse(&a.agents).expect("clap checked the value"),
        },
        command: std::env::args().collect(),
        scene_block: a.scene_block,
        shard: match (&a.shard, a.shards) {
            (Some(s), _) => Some(harness::shard::Shard::parse(s).map_err(anyhow::Error::msg)?),
            (None, Some(n)) => {
                Some(harness::shard::Shard::from_env(n, |k| std::env::var(k).ok()).map_err(anyhow::Error::msg)?)
            }
            (None, None) => None,
        },
        checkpoints: if checkpoints.is_empty() {
            serde_json::Value::Null
        } else {
            serde_json::Value::Object(checkpoints)
        },
    };
    // Held over the simulation and the report, so no other process writes the directory between.
    let _lock = harness::experiment::RunLock::acquire(&a.out)?;
    let planned = harness::experiment::planned_units(&spec, &run_once);
    if seeds.len() > 1 && !run_once.is_empty() {
        println!(
            "{} deterministic: simulated at seed {} only, checked on {} scenes at seed {}",
            run_once.join(", "),
            seeds[0],
            a.scene_block.min(scenes.len()),
            seeds[1]
        );
    }
    let total: usize = planned
        .iter()
        .map(|(_, _, b)| scenes[b.first..b.end].iter().map(|s| s.frames.len().saturating_sub(1)).sum::<usize>())
        .sum();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg:28} [{bar:30}] {percent}% of scene-frames, {elapsed} elapsed, ETA {eta}")
            .expect("valid progress template")
            .progress_chars("=> "),
    );
    let summary = harness::experiment::run(
        &spec,
        &|n| registry.create(n),
        |name, seed, status| {
            let verb = if *status == harness::experiment::UnitStatus::Resumed { "resumed" } else { "running" };
            bar.set_message(format!("{verb} {name} seed {seed}"));
        },
        |n| bar.set_position(n as u64),
    )?;
    bar.finish_and_clear();
    let Some(summary) = summary else {
        let shard = spec.shard.map(|s| format!("shard {}/{}", s.index, s.count)).unwrap_or_default();
        println!(
            "{shard}: {} work unit(s) done in {}; combine the shards with `bench merge DIR... --out DIR`",
            planned.len(),
            a.out.display()
        );
        return Ok(());
    };
    print_summary(&summary, &names);
    let failures = summary["planner_failures"].as_array().map(Vec::len).unwrap_or(0);
    report(&a.out)?;
    if failures > 0 {
        eprintln!(
            "{failures} scene(s) failed in the planner (counted as failed scenes, marked † in the tables); \
             see planner_failures in summary.json"
        );
        std::process::exit(EXIT_PLANNER_ERRORS);
    }
    Ok(())
}

/// Exit status of a `bench run` that finished and reported, but in which some planner failed
/// some scene (an error, a panic, a non-finite plan, over the step budget): scripts can tell it
/// from success (0) and from a run that could not be done (1).
const EXIT_PLANNER_ERRORS: i32 = 3;

fn registry(m: &ModelArgs, step_budget: std::time::Duration) -> Result<planners::Registry> {
    learned::Profile::named(&m.profile)?;
    Ok(planners::Registry {
        step_budget,
        models: m.models.clone(),
        profile: m.profile.clone(),
        device: learned::parse_device(&m.device).map_err(anyhow::Error::msg)?,
    })
}

fn export_model(a: ExportModelArgs) -> Result<()> {
    let method = learned::Method::from_name(&a.planner)
        .with_context(|| format!("--planner {}: expected bc-perturb or bptt", a.planner))?;
    let loaded =
        learned::checkpoint::load(&a.model.models, method.name(), &a.model.profile, a.seed, learned::tch::Device::Cpu)?;
    learned::torchscript::export(&loaded.net, method, &a.out)?;
    println!(
        "wrote {} ({} seed {}, {} profile); run it with --planners torchscript:{}",
        a.out.display(),
        method.name(),
        a.seed,
        a.model.profile,
        a.out.display()
    );
    Ok(())
}

fn train(mut a: TrainArgs, cache: PathBuf) -> Result<()> {
    if a.agents == "reactive" && !a.model.profile.split('+').any(|kv| kv == learned::profile::AGENTS_REACTIVE) {
        a.model.profile = format!("{}+{}", a.model.profile, learned::profile::AGENTS_REACTIVE);
    }
    let profile = learned::Profile::named(&a.model.profile)?;
    let methods: Vec<learned::Method> = if a.planner == "all" {
        learned::METHODS.to_vec()
    } else {
        a.planner
            .split(',')
            .map(|n| {
                learned::Method::from_name(n.trim()).with_context(|| {
                    format!("--planner {n}: `bench train` trains {}", learned::METHODS.map(|m| m.name()).join(", "))
                })
            })
            .collect::<Result<_>>()?
    };
    let seeds: Vec<u64> = a
        .seeds
        .split(',')
        .map(|s| s.trim().parse::<u64>().with_context(|| format!("--seeds: `{s}` is not a seed")))
        .collect::<Result<_>>()?;
    let shard = a.shard.as_deref().map(harness::shard::Shard::parse).transpose().map_err(anyhow::Error::msg)?;
    let mut jobs = Vec::new();
    for &m in &methods {
        for &seed in &seeds {
            let key = format!("train;planner={};seed={seed};profile={}", m.name(), profile.name);
            if shard.is_some_and(|s| !s.contains(&key)) {
                continue;
            }
            match learned::checkpoint::status(&a.model.models, m, &profile, seed) {
                Ok(()) if !a.force => println!("{} seed {seed}: a matching checkpoint exists; skipped", m.name()),
                _ => jobs.push((m, seed)),
            }
        }
    }
    train_jobs(&jobs, &profile, &a.model, &cache)
}

/// Trains each (planner, seed) of `jobs` under `profile`, with a progress bar, and writes the
/// checkpoints into `--models`.
fn train_jobs(jobs: &[(learned::Method, u64)], profile: &learned::Profile, m: &ModelArgs, cache: &Path) -> Result<()> {
    if jobs.is_empty() {
        return Ok(());
    }
    let device = learned::parse_device(&m.device).map_err(anyhow::Error::msg)?;
    // BPTT and the RL planners may start from BC-perturb of their seed: train that first when
    // it is not ready.
    let mut jobs = jobs.to_vec();
    for &(method, seed) in jobs.clone().iter() {
        let bc = (learned::Method::BcPerturb, seed);
        if method.starts_from_bc(profile)
            && !jobs.contains(&bc)
            && learned::checkpoint::status(&m.models, learned::Method::BcPerturb, profile, seed).is_err()
        {
            println!(
                "{} seed {seed} starts from bc-perturb seed {seed}, which is not ready; training it first",
                method.name()
            );
            jobs.push(bc);
        }
    }
    // Seed by seed (BC-perturb of a seed before the planners that start from it), so a job
    // stopped half way leaves whole seeds.
    jobs.sort_by_key(|&(method, seed)| (seed, method.starts_from_bc(profile)));
    eprintln!(
        "loading {} training scenes ({}) ...",
        profile.train_scenes + profile.val_scenes,
        learned::checkpoint::data_description(profile)
    );
    let data = learned::checkpoint::training_data(profile, Some(cache))?;
    let mut done: Vec<(learned::Method, f64)> = Vec::new();
    for (k, &(method, seed)) in jobs.iter().enumerate() {
        let left = whole_job_left_s(&done, &jobs[k..]).map_or(String::new(), |s| {
            format!(", whole job about {} left", indicatif::HumanDuration(std::time::Duration::from_secs_f64(s)))
        });
        let steps = profile.settings(method).steps;
        let bar = ProgressBar::new(steps as u64);
        bar.set_style(
            ProgressStyle::with_template("{msg:40} [{bar:30}] {pos}/{len} steps, {elapsed} elapsed, ETA {eta}")
                .expect("valid progress template")
                .progress_chars("=> "),
        );
        let label = format!("[{}/{}{left}] {} seed {seed}", k + 1, jobs.len(), method.name());
        bar.set_message(label.clone());
        let mut last_val = f64::NAN;
        let manifest =
            learned::checkpoint::train_and_save(method, profile, seed, &data, &m.models, device, |e| match e {
                learned::train::TrainEvent::Step { done, loss } => {
                    bar.set_position(done as u64);
                    bar.set_message(format!("{label} loss {loss:.4} val {last_val:.4}"));
                }
                learned::train::TrainEvent::Curve(p) => {
                    last_val = p.val_loss;
                    // Without a terminal the bar is hidden: a line per curve point shows a long
                    // job's progress in its log.
                    if bar.is_hidden() {
                        let closed_loop = p.closed_loop.as_ref().map_or(String::new(), |c| {
                            format!(
                                ", closed loop: failures {} (D2R {}, front {}, rear {}, side {}), colliding frames {}",
                                c.failures, c.by_kind.d2r, c.by_kind.front, c.by_kind.rear, c.by_kind.side, c.collision_frames
                            )
                        });
                        eprintln!("{label}: step {}/{steps}, validation loss {:.4}{closed_loop}", p.step, p.val_loss);
                    }
                }
            })?;
        bar.finish_and_clear();
        let curve = &manifest.curve;
        let (first, last) = (curve.first(), curve.last());
        // The point whose weights were saved: the kept one where closed-loop validation chose it.
        let saved = manifest.kept_step.and_then(|k| curve.iter().find(|p| p.step == k)).or(last);
        let progress = match (first.and_then(|p| p.closed_loop.as_ref()), saved.and_then(|p| p.closed_loop.as_ref())) {
            (Some(a), Some(b)) => format!(
                "validation ({} scenes, closed loop): failures {} -> {}, colliding frames {} -> {}, mean return {:.0} -> {:.0} (the weights of step {})",
                b.scenes,
                a.failures,
                b.failures,
                a.collision_frames,
                b.collision_frames,
                a.mean_return,
                b.mean_return,
                saved.map_or(0, |p| p.step)
            ),
            _ => format!(
                "validation loss {:.4} -> {:.4}",
                first.map_or(f64::NAN, |p| p.val_loss),
                last.map_or(f64::NAN, |p| p.val_loss)
            ),
        };
        println!(
            "{} seed {seed}: {} steps in {:.0} s, {:.0} samples/s; {progress}; {}",
            method.name(),
            manifest.steps,
            manifest.train_seconds,
            manifest.samples_per_s,
            learned::checkpoint::paths(&m.models, method.name(), &profile.name, seed).0.display()
        );
        done.push((method, manifest.train_seconds));
    }
    Ok(())
}

/// The time the `remaining` training jobs will take, from the ones `done` (planner, seconds):
/// each remaining job as long as the mean of the done jobs of its planner, or of all done jobs
/// where its planner has none yet; `None` before the first job ends.
fn whole_job_left_s(done: &[(learned::Method, f64)], remaining: &[(learned::Method, u64)]) -> Option<f64> {
    let mean = |of: &dyn Fn(&learned::Method) -> bool| {
        let secs: Vec<f64> = done.iter().filter(|(m, _)| of(m)).map(|(_, s)| *s).collect();
        (!secs.is_empty()).then(|| secs.iter().sum::<f64>() / secs.len() as f64)
    };
    let overall = mean(&|_| true)?;
    Some(remaining.iter().map(|(m, _)| mean(&|d| d == m).unwrap_or(overall)).sum())
}

/// `bench sweep`: each point is a profile with overrides (`cpu+w_entropy=0.7+w_kl=0.3`), whose
/// checkpoints `bench run` trains first, run into `DIR/points/{point}`; then `DIR/sweep.json`
/// and the sweep's report.
fn sweep(a: SweepArgs, cache: PathBuf) -> Result<()> {
    let base = learned::Profile::named(&a.model.profile)?;
    if base.name.contains('+') {
        bail!("--profile {}: give the base profile; the sweep adds the overrides", base.name);
    }
    let (axes, x): (Vec<(&str, &[f64])>, &str) = match a.planner.as_str() {
        "sac-imkl" => {
            if !a.kl.is_empty() {
                bail!("--kl is SAC-ExKL's; sac-imkl sweeps --w-kl and --w-entropy");
            }
            let x = if a.w_kl.len() > 1 || a.w_entropy.len() <= 1 { "w_kl" } else { "w_entropy" };
            (vec![("w_entropy", &a.w_entropy[..]), ("w_kl", &a.w_kl[..])], x)
        }
        "sac-exkl" => {
            if !a.w_kl.is_empty() || !a.w_entropy.is_empty() {
                bail!("--w-kl and --w-entropy are SAC-ImKL's; sac-exkl sweeps --kl");
            }
            (vec![("kl", &a.kl[..])], "kl")
        }
        other => bail!("--planner {other}: `bench sweep` sweeps sac-imkl or sac-exkl"),
    };
    // The grid: every combination of the given values (an axis left out keeps the profile's).
    let mut points: Vec<Vec<(&str, f64)>> = vec![vec![]];
    for (key, values) in axes.iter().filter(|(_, v)| !v.is_empty()) {
        points = points
            .into_iter()
            .flat_map(|p| values.iter().map(move |v| [p.clone(), vec![(*key, *v)]].concat()))
            .collect();
    }
    if points.iter().all(Vec::is_empty) {
        bail!("no values to sweep: give e.g. --w-kl 0,0.1,0.3 (sac-imkl) or --kl 0,0.3,1 (sac-exkl)");
    }
    let mut index = reports::sweep::Sweep { planner: a.planner.clone(), x: x.to_string(), points: Vec::new() };
    for (k, point) in points.iter().enumerate() {
        let label: Vec<String> = point.iter().map(|(key, v)| format!("{key}={v}")).collect();
        let profile = format!("{}+{}", base.name, label.join("+"));
        let run_dir = PathBuf::from("points").join(label.join(","));
        println!("== point {}/{}: {} ({profile})", k + 1, points.len(), label.join(", "));
        run(
            RunArgs {
                planners: a.planner.clone(),
                seeds: a.seeds,
                scenes: a.scenes.clone(),
                count: a.count,
                out: a.out.join(&run_dir),
                kinematics: DEFAULT_KINEMATICS.into(),
                step_budget_s: DEFAULT_STEP_BUDGET_S,
                route: "on".into(),
                agents: "log".into(),
                scene_block: harness::shard::DEFAULT_SCENE_BLOCK,
                shard: None,
                shards: None,
                model: ModelArgs { profile: profile.clone(), ..a.model.clone() },
            },
            cache.clone(),
        )?;
        index.points.push(reports::sweep::SweepPoint {
            params: point.iter().map(|(key, v)| (key.to_string(), *v)).collect(),
            profile,
            run: run_dir,
        });
    }
    let path = a.out.join("sweep.json");
    std::fs::write(&path, serde_json::to_string_pretty(&index)?)
        .with_context(|| format!("writing {}", path.display()))?;
    report(&a.out)
}

/// `bench perf`: the four throughput layers of [`learned::perf`] at the current thread count.
fn perf(a: PerfArgs, cache: PathBuf) -> Result<()> {
    let set = named_set(&a.scenes, a.count, Some(cache))?;
    let scenes = set.load_all()?;
    if scenes.is_empty() {
        bail!("the scene set {} is empty", set.name());
    }
    let layers = a
        .layers
        .iter()
        .map(|n| {
            learned::perf::PerfLayer::from_name(n)
                .with_context(|| format!("unknown perf layer {n:?} (the layers are sim, reactive, obs, inference)"))
        })
        .collect::<Result<Vec<_>>>()?;
    let r = learned::perf::measure(&scenes, &learned::perf::PerfOptions { layers, min_passes: a.passes });
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("{} scenes, {} scene-steps, {} thread(s) of {} core(s):", r.scenes, r.scene_steps, r.threads, r.cores);
        let line = |what: &str, rate: Option<f64>| match rate {
            Some(v) => println!("  {what:<16} {v:>12.0} steps/s ({:.0} per thread)", v / r.threads as f64),
            None => println!("  {what:<16} {:>12} (not measured)", "-"),
        };
        line("simulation", r.sim_steps_per_s);
        line("reactive agents", r.reactive_steps_per_s);
        line("+ observations", r.obs_steps_per_s);
        line("+ cpu backbone", r.inference_steps_per_s);
    }
    Ok(())
}

fn merge(a: MergeArgs) -> Result<()> {
    harness::experiment::merge(&a.dirs, &a.out, std::env::args().collect())
        .with_context(|| format!("merging into {}", a.out.display()))?;
    report(&a.out)
}

fn replay(a: ReplayArgs) -> Result<()> {
    let (units, wrote) = reports::replay(&a.dir, a.worst, a.mcap.as_deref())
        .with_context(|| format!("replaying the worst units of {}", a.dir.display()))?;
    for u in &units {
        println!(
            "{:>3}. {} seed {} scene {} ({}): {} failure events, {} colliding frames, D2R max {:.2} m",
            u.rank, u.planner, u.seed, u.scene_index, u.scene_id, u.failure_events, u.collision_frames, u.d2r_max_m
        );
    }
    for path in &wrote {
        println!("wrote {}", path.display());
    }
    if a.spawn {
        let rrd = &wrote[0];
        match std::process::Command::new("rerun").arg(rrd).spawn() {
            Ok(_) => println!("opened {} in the Rerun viewer", rrd.display()),
            Err(e) => bail!(
                "could not start the Rerun viewer (`rerun`): {e}; install it with `pip install rerun-sdk==0.36.3`, \
                 or open {} later",
                rrd.display()
            ),
        }
    }
    Ok(())
}

/// The report of `bench run` and `bench merge`: the default options.
fn report(dir: &Path) -> Result<()> {
    report_with(dir, &reports::ReportOptions::default())
}

/// `bench report DIR`, also the last step of `bench run`: lists what it wrote.
fn report_with(dir: &Path, options: &reports::ReportOptions) -> Result<()> {
    let wrote = reports::report_with(dir, options).with_context(|| format!("reporting {}", dir.display()))?;
    for path in wrote {
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn print_summary(summary: &serde_json::Value, names: &[String]) {
    let cols = [
        ("ade_m", "ADE m"),
        ("d2r_mean_m", "D2R m"),
        ("d2r_fail", "D2R≥4"),
        ("cl_frames", "μCL"),
        ("cl_fail", "CL≥1"),
        ("acc_abs_mean_mps2", "ACC"),
        ("acc_over_2_pct", "ACC≥2 %"),
        ("failure", "Failure"),
        ("failed_scenes_unique", "failed scenes"),
    ];
    print!("{:20}", "planner");
    for (_, h) in cols {
        print!(" {h:>16}");
    }
    println!();
    for n in names {
        print!("{n:20}");
        for (k, _) in cols {
            let v = &summary["planners"][n][k];
            match (v["mean"].as_f64(), v["std"].as_f64()) {
                (None, _) => print!(" {:>16}", "–"),
                (Some(mean), Some(sd)) => print!(" {:>16}", format!("{mean:.2} ± {sd:.2}")),
                (Some(mean), None) => print!(" {mean:>16.2}"),
            }
        }
        println!();
    }
}

#[derive(serde::Deserialize)]
struct TrajectoryFile {
    x: Vec<f64>,
    y: Vec<f64>,
    yaw: Vec<f64>,
}

fn score(a: ScoreArgs, cache: PathBuf) -> Result<()> {
    let scene = named_set(&a.scenes, None, Some(cache))?.scene(a.scene)?;
    let text = std::fs::read_to_string(&a.trajectory).with_context(|| format!("reading {}", a.trajectory.display()))?;
    let t: TrajectoryFile = serde_json::from_str(&text).with_context(|| {
        format!("{}: expected {{\"x\": [...], \"y\": [...], \"yaw\": [...]}}", a.trajectory.display())
    })?;
    let n = scene.frames.len();
    if t.x.len() != n || t.y.len() != n || t.yaw.len() != n {
        bail!(
            "{}: scene {} has {n} frames, the trajectory has x {}, y {}, yaw {} values",
            a.trajectory.display(),
            scene.id,
            t.x.len(),
            t.y.len(),
            t.yaw.len()
        );
    }
    if let Some(i) = (0..n).find(|&i| !(t.x[i].is_finite() && t.y[i].is_finite() && t.yaw[i].is_finite())) {
        bail!("{}: pose {i} is not finite", a.trajectory.display());
    }
    // Poses are world coordinates of the scene's frame: one far from the logged ego (further than
    // any drive of a scene goes) is in another frame or in other units, and its metrics would
    // overflow into nonsense.
    const FARTHEST_M: f64 = 100_000.0;
    for (i, f) in scene.frames.iter().enumerate() {
        let d = scenarios::Point::new(t.x[i], t.y[i]).distance(f.ego.position);
        if !(d <= FARTHEST_M) {
            bail!(
                "{}: pose {i} is {d:.3e} m from the logged ego of scene {} (at most {FARTHEST_M} m): poses must be in \
                 the scene's world frame, in metres",
                a.trajectory.display(),
                scene.id
            );
        }
    }
    let poses: Vec<harness::kinematics::EgoPose> = (0..n)
        .map(|i| harness::kinematics::EgoPose {
            position: scenarios::Point::new(t.x[i], t.y[i]),
            yaw_rad: t.yaw[i],
            speed_mps: 0.0,
        })
        .collect();
    let mode = harness::agents::AgentMode::parse(&a.agents).expect("clap checked the value");
    let (frames, m) = harness::metrics::score_in(&scene, mode, &poses);
    let frames: Vec<serde_json::Value> = frames
        .iter()
        .map(|f| {
            serde_json::json!({
                "collision": f.collision.map(|c| c.name()).unwrap_or("none"),
                "collision_track_id": f.collision_track_id,
                "collision_class": f.collision_class.map(|c| c.name()),
                "at_fault": f.at_fault,
                "ttc_s": f.ttc_s,
                "displacement_m": f.displacement_m,
                "d2r_m": f.d2r_m,
                "speed_mps": f.speed_mps,
                "accel_mps2": f.accel_mps2,
            })
        })
        .collect();
    let mut summary = serde_json::to_value(&m)?;
    summary["failure"] = m.failure().into();
    summary["scene_id"] = scene.id.clone().into();
    let _ = a.json;
    println!("{}", serde_json::json!({ "frames": frames, "summary": summary }));
    Ok(())
}

fn resolve(args: &SetArgs, cache: PathBuf) -> Result<SceneSet> {
    match (&args.set, &args.input) {
        (Some(split), None) => named_set(split.name(), args.count, (!args.no_cache).then_some(cache)),
        (None, Some(path)) => {
            let set = match args.format.as_deref() {
                None => SceneSet::from_source(&path.to_string_lossy()),
                Some(f @ ("l5kit" | "lyft" | "waymo" | "av2")) => {
                    SceneSet::from_source(&format!("{f}:{}", path.display()))
                }
                Some(other) => bail!("unknown --format `{other}` (expected l5kit, waymo or av2)"),
            };
            match (&args.map, &args.meta, &set) {
                (Some(pb), Some(meta), SceneSet::Lyft { .. }) => Ok(set.with_lyft_map(pb.clone(), meta.clone())),
                (Some(_), _, _) => bail!("--map and --meta apply to l5kit datasets only"),
                _ => Ok(set),
            }
        }
        _ => bail!("name a scene set: --set heldout|train, or --input FILE.mcap"),
    }
}

fn progress(len: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} scenes, {elapsed} elapsed, ETA {eta}")
            .expect("valid progress template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

fn scenes(cmd: ScenesCommand, cache: PathBuf) -> Result<()> {
    match cmd {
        ScenesCommand::Generate(a) => {
            let set = resolve(&a.set, cache)?;
            let bar = progress(set.len()?, "generating");
            let (mut scenes, mut frames) = (0usize, 0usize);
            set.for_each_block(|_, block| {
                scenes += block.len();
                frames += block.iter().map(|s| s.frames.len()).sum::<usize>();
                bar.set_position(scenes as u64);
                Ok(())
            })?;
            bar.finish_and_clear();
            let place = match &set {
                SceneSet::Generated { cache: Some(dir), .. } => {
                    format!(", cached under {}", dir.join("scenes").display())
                }
                _ => String::new(),
            };
            println!("{}: {scenes} scenes, {frames} frames{place}", set.name());
        }
        ScenesCommand::Stats(a) => {
            let set = resolve(&a.set, cache)?;
            let bar = progress(set.len()?, "describing");
            let st = stats::set_stats(&set, |n| bar.set_position(n as u64))?;
            bar.finish_and_clear();
            let mut out = std::io::stdout().lock();
            if a.json {
                writeln!(out, "{}", serde_json::to_string(&st)?)?;
            } else {
                let v = serde_json::to_value(&st)?;
                for (k, val) in v.as_object().expect("stats serialise to an object") {
                    writeln!(out, "{k:34} {val}")?;
                }
            }
        }
        ScenesCommand::Export(a) | ScenesCommand::Import(a) => {
            let set = resolve(&a.set, cache)?;
            let bar = progress(set.len()?, "exporting");
            let mut w = store::SceneWriter::create(&a.out)?;
            let mut n = 0;
            set.for_each_block(|_, block| {
                for s in &block {
                    w.write(s)?;
                }
                n += block.len();
                bar.set_position(n as u64);
                Ok(())
            })?;
            let written = w.finish()?;
            bar.finish_and_clear();
            println!("wrote {written} scenes to {}", a.out.display());
        }
        ScenesCommand::Render(a) => {
            let set = resolve(&a.set, cache)?;
            let scene = set.scene(a.index)?;
            let opts = reports::SvgOptions { frame: a.frame, half_view_m: a.half_view_m, ..Default::default() };
            std::fs::write(&a.out, reports::scene_svg(&scene, &opts))
                .with_context(|| format!("writing {}", a.out.display()))?;
            println!("wrote {} (scene {}, frame {})", a.out.display(), scene.id, a.frame);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use learned::Method::{BcPerturb, Sac};

    #[test]
    fn the_whole_job_eta_counts_each_remaining_job_by_its_planner() {
        assert_eq!(whole_job_left_s(&[], &[(BcPerturb, 0)]), None);
        let done = [(BcPerturb, 100.0), (BcPerturb, 200.0), (Sac, 600.0)];
        // A BC-perturb at its mean (150 s), a SAC at its own (600 s), a PPO (none done yet) at
        // the mean of all done (300 s).
        let left = whole_job_left_s(&done, &[(BcPerturb, 1), (Sac, 1), (learned::Method::Ppo, 1)]).unwrap();
        assert!((left - 1050.0).abs() < 1e-9, "{left}");
    }
}
