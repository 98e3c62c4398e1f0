//! `bench`: the command line of the benchmark harness. Parses flags and wires the crates
//! together; the work itself lives in `scenarios`, `reports` and (as they land) `harness` and
//! `planners`.

use std::io::Write;
use std::path::PathBuf;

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
}

#[derive(Subcommand, Debug)]
enum ScenesCommand {
    /// Generate a split of the embedded urban world (train scenes go to the on-disk cache).
    Generate(GenerateArgs),
    /// Describe a scene set: frames, agents, ego speed and acceleration, events, set hash.
    Stats(StatsArgs),
    /// Write a scene set to an MCAP file.
    Export(ExportArgs),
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
    /// An MCAP scene file written by `bench scenes export`.
    #[arg(long)]
    input: Option<PathBuf>,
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
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("setting up the thread pool")?;
    }
    let cache = cli.cache_dir.clone().unwrap_or_else(set::default_cache_dir);
    match cli.command {
        Command::Scenes(cmd) => scenes(cmd, cache),
    }
}

fn resolve(args: &SetArgs, cache: PathBuf) -> Result<SceneSet> {
    match (&args.set, &args.input) {
        (Some(split), None) => {
            let s = SceneSet::generated(*split, args.count);
            // Train scenes are worth keeping; the held-out set is made in a few seconds.
            Ok(if *split == Split::Train && !args.no_cache { s.with_cache(cache) } else { s })
        }
        (None, Some(path)) => Ok(SceneSet::file(path)),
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
        ScenesCommand::Export(a) => {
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
            let scene = match &set {
                SceneSet::Generated { split, count, .. } => {
                    if a.index >= *count {
                        bail!("scene index {} is outside the set ({count} scenes)", a.index);
                    }
                    scenarios::generated::generate(*split, a.index as u64)?
                }
                SceneSet::File(_) => set
                    .load_all()?
                    .into_iter()
                    .nth(a.index)
                    .with_context(|| format!("scene index {} is outside {}", a.index, set.name()))?,
            };
            let opts = reports::SvgOptions { frame: a.frame, half_view_m: a.half_view_m, ..Default::default() };
            std::fs::write(&a.out, reports::scene_svg(&scene, &opts))
                .with_context(|| format!("writing {}", a.out.display()))?;
            println!("wrote {} (scene {}, frame {})", a.out.display(), scene.id, a.frame);
        }
    }
    Ok(())
}
