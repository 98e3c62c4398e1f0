//! The command line of `bench`: every subcommand's flags, as clap parses them. Nothing here
//! decides anything; `main` hands the parsed values to the crates.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use scenarios::generated::Split;

/// Closed-loop benchmark harness for driving planners.
#[derive(Parser, Debug)]
#[command(name = "bench", version, about, long_about = None)]
pub struct Cli {
    /// Worker threads (default: all cores). Results never depend on it.
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    /// Folder for cached generated scenes (default: $BENCH_CACHE_DIR, else ~/.cache/bench).
    #[arg(long, global = true)]
    pub cache_dir: Option<PathBuf>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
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
pub struct PerfArgs {
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub set: SceneChoice,
    /// Layers to measure, separated by commas: `sim`, `reactive`, `obs`, `inference` (all by
    /// default).
    #[arg(long, value_delimiter = ',', default_value = "sim,reactive,obs,inference")]
    pub layers: Vec<String>,
    /// Fewest passes per layer (a long steady load for a profiler such as `perf record`).
    #[arg(long, default_value_t = 3)]
    pub passes: usize,
}

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// The planner: `sac-imkl` (coefficients --w-kl, --w-entropy) or `sac-exkl` (--kl).
    #[arg(long)]
    pub planner: String,
    /// SAC-ImKL's w_KL values, separated by commas.
    #[arg(long, value_delimiter = ',')]
    pub w_kl: Vec<f64>,
    /// SAC-ImKL's w_H (entropy) values, separated by commas.
    #[arg(long, value_delimiter = ',')]
    pub w_entropy: Vec<f64>,
    /// SAC-ExKL's KL weights α, separated by commas.
    #[arg(long, value_delimiter = ',')]
    pub kl: Vec<f64>,
    #[command(flatten)]
    pub seeds: SeedArgs,
    #[command(flatten)]
    pub set: SceneChoice,
    /// Sweep directory: `points/` (one run per point), `sweep.json`, then the report.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
}

#[derive(Args, Debug)]
pub struct ExportModelArgs {
    /// The planner: `bc-perturb` or `bptt`.
    #[arg(long)]
    pub planner: String,
    /// The seed of the checkpoint.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file (`.pt`).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Which scenes, the same for `bench run`, `bench sweep` and `bench perf`.
#[derive(Args, Debug, Clone)]
pub struct SceneChoice {
    /// Scene set: `heldout`, `train`, an MCAP scene file, or a real log as `l5kit:DIR`, `waymo:FILE` or `av2:DIR`.
    #[arg(long, default_value = "heldout")]
    pub scenes: String,
    /// Use only the first N scenes of the set.
    #[arg(long)]
    pub count: Option<usize>,
}

/// Which seeds, the same for `bench run`, `bench train` and `bench sweep`.
#[derive(Args, Debug, Clone)]
pub struct SeedArgs {
    /// Number of seeds: 0, 1, …, N−1.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// The seeds themselves instead, separated by commas (e.g. `0,2`).
    #[arg(long, value_delimiter = ',', conflicts_with = "seeds")]
    pub seed_list: Option<Vec<u64>>,
}

impl SeedArgs {
    /// The seeds asked for; an error when there are none.
    pub fn list(&self) -> anyhow::Result<Vec<u64>> {
        let seeds: Vec<u64> = match &self.seed_list {
            Some(list) => list.clone(),
            None => (0..self.seeds).collect(),
        };
        if seeds.is_empty() {
            anyhow::bail!(
                "--seeds 0 runs nothing: give the number of seeds, 1 or more (seeds 0 … N−1), or --seed-list"
            );
        }
        let mut sorted = seeds.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != seeds.len() {
            anyhow::bail!("--seed-list names a seed twice");
        }
        Ok(seeds)
    }
}

/// Where learned planners come from, shared by `bench run` and `bench train`.
#[derive(Args, Debug, Clone)]
pub struct ModelArgs {
    /// Training profile: `smoke` (seconds, for tests), `cpu` (fits 2 cores) or `paper` (GPU sizes).
    #[arg(long, default_value = "cpu")]
    pub profile: String,
    /// Checkpoint folder.
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
    /// libtorch device: `cpu`, `cuda` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Planners to train, separated by commas: `bc-perturb`, `bptt`, `ppo`, `sac`, `sac-exkl`,
    /// `sac-imkl` (or `all` for the six).
    #[arg(long, alias = "planner")]
    pub planners: String,
    #[command(flatten)]
    pub seeds: SeedArgs,
    /// Train again even where a matching checkpoint exists.
    #[arg(long)]
    pub force: bool,
    /// Train only shard I of N of the (planner, seed) jobs, by the same stable hash as `bench run`.
    #[arg(long)]
    pub shard: Option<String>,
    /// The RL planners' training episodes: other agents replayed (`log`) or reactive
    /// (`reactive`: the profile `PROFILE+agents=reactive`, whose RL checkpoints are its own).
    #[arg(long, default_value = "log", value_parser = ["log", "reactive"])]
    pub agents: String,
    #[command(flatten)]
    pub model: ModelArgs,
}

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The run directory (`bench run --out`).
    pub dir: PathBuf,
    /// How many (planner, seed, scene) units, worst first: by failure events, then colliding
    /// frames, then the largest distance to the logged path.
    #[arg(long, default_value_t = 5)]
    pub worst: usize,
    /// Also write the units as MCAP for Foxglove to this file.
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// Open the recording in the Rerun viewer (the `rerun` command, version 0.36.3).
    #[arg(long)]
    pub spawn: bool,
}

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// The run directory (`bench run --out`).
    pub dir: PathBuf,
    /// The planner every other is compared with in compare.md (default: bc-perturb where it ran, else idm).
    #[arg(long)]
    pub reference: Option<String>,
    /// A claims file to check in claims.md instead of the SoftCTRL paper's (format: docs/reports.md).
    #[arg(long)]
    pub claims: Option<PathBuf>,
}

/// `bench run --kinematics` when not given (and the kinematics of every `bench sweep` run).
pub const DEFAULT_KINEMATICS: &str = "default";
/// `bench run --step-budget-s` when not given (and the budget of every `bench sweep` run), s.
pub const DEFAULT_STEP_BUDGET_S: f64 = 10.0;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Planners: names separated by commas, `baselines`, or `all` (the six learned planners);
    /// repeat the flag for several `exec:` planners (each runs to the end of its value). The
    /// planners this build knows are listed under `--help`.
    #[arg(long, required = true)]
    pub planners: Vec<String>,
    #[command(flatten)]
    pub seeds: SeedArgs,
    #[command(flatten)]
    pub set: SceneChoice,
    /// Run directory (created; a rerun resumes it).
    #[arg(long)]
    pub out: PathBuf,
    /// Kinematic limits: `default` (45°/s, 6 m/s²) or `l5kit` (its per-step bounds, 60 m/s²).
    #[arg(long, default_value = DEFAULT_KINEMATICS, value_parser = harness::kinematics::KinematicLimits::NAMES)]
    pub kinematics: String,
    /// Longest a planner may take for one lockstep call, s.
    #[arg(long, default_value_t = DEFAULT_STEP_BUDGET_S)]
    pub step_budget_s: f64,
    /// Show planners the route and goal (`on`, as nuPlan and Waymax do) or hide them (`off`, the
    /// paper's input, for an ablation row; a run directory holds one or the other).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub route: String,
    /// The other agents: `log` (replayed, the paper's setting) or `reactive` (moving vehicles
    /// follow their logged path with an IDM that slows them for the ego and each other, as
    /// nuPlan's reactive agents; a run directory holds one or the other).
    #[arg(long, default_value = "log", value_parser = ["log", "reactive"])]
    pub agents: String,
    /// Scenes per work unit (a unit is a planner, a seed and a block of this many scenes).
    #[arg(long, default_value_t = harness::shard::DEFAULT_SCENE_BLOCK)]
    pub scene_block: usize,
    /// Run only shard I of N of the work units (`bench merge` combines the shards).
    #[arg(long, conflicts_with = "shards")]
    pub shard: Option<String>,
    /// Run one of N shards, its index from SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX.
    #[arg(long)]
    pub shards: Option<usize>,
    #[command(flatten)]
    pub model: ModelArgs,
}

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// Run directories to combine: shards of one run, or runs of the same scene set and simulator.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// The merged run directory (then reported as usual).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct ScoreArgs {
    /// Scene set: `heldout`, `train`, an MCAP scene file, or a real log as `l5kit:DIR`, `waymo:FILE` or `av2:DIR`.
    #[arg(long, default_value = "heldout")]
    pub scenes: String,
    /// Scene index within the set.
    #[arg(long)]
    pub scene: usize,
    /// JSON file `{"x": [...], "y": [...], "yaw": [...]}`: world poses, one per frame from frame 0.
    #[arg(long)]
    pub trajectory: PathBuf,
    /// Print one JSON object (every frame and the scene's metrics) instead of the summary lines.
    #[arg(long)]
    pub json: bool,
    /// The other agents the trajectory is scored against: `log` or `reactive` (rebuilt from the
    /// scene and the trajectory, as `bench run --agents reactive` simulates them).
    #[arg(long, default_value = "log", value_parser = ["log", "reactive"])]
    pub agents: String,
}

#[derive(Subcommand, Debug)]
pub enum ScenesCommand {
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
pub struct SetArgs {
    /// Generated split: `heldout` (100 scenes) or `train` (16,000 by default).
    #[arg(long, conflicts_with = "input")]
    pub set: Option<Split>,
    /// Number of scenes of the split, from index 0 (default: the split's size).
    #[arg(long, requires = "set")]
    pub count: Option<usize>,
    /// A stored set: an MCAP scene file written by `bench scenes export`, or a real log as
    /// `FORMAT:PATH` (`l5kit:DIR`, `waymo:FILE`, `av2:DIR`).
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Format of `--input` when it is a real log: `l5kit`, `waymo` or `av2` (same as
    /// `--input FORMAT:PATH`).
    #[arg(long, requires = "input")]
    pub format: Option<String>,
    /// l5kit only: the `semantic_map.pb` to use (else looked up beside the zarr or in the
    /// dataset root).
    #[arg(long, requires = "meta")]
    pub map: Option<PathBuf>,
    /// l5kit only: the `meta.json` holding `world_to_ecef`, with `--map`.
    #[arg(long, requires = "map")]
    pub meta: Option<PathBuf>,
    /// Generate train scenes afresh instead of reading or filling the cache.
    #[arg(long)]
    pub no_cache: bool,
}

#[derive(Args, Debug)]
pub struct GenerateArgs {
    #[command(flatten)]
    pub set: SetArgs,
}

#[derive(Args, Debug)]
pub struct StatsArgs {
    #[command(flatten)]
    pub set: SetArgs,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    #[command(flatten)]
    pub set: SetArgs,
    /// Output file (`.mcap`).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    pub set: SetArgs,
    /// Scene index within the set.
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// Frame whose agents are drawn.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Half-size of the view around the ego, m.
    #[arg(long, default_value_t = 80.0)]
    pub half_view_m: f64,
    /// Output file (`.svg`).
    #[arg(long)]
    pub out: PathBuf,
}
