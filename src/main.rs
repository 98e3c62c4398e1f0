//! `bench`: the command line of the benchmark harness. It parses flags ([`cli`]) and dispatches
//! each subcommand to the crates that do the work; its modules only turn flags into the crates'
//! types and print what comes back, with progress bars on long work.
//!
//! Features: `learned` (the learned planners, training and TorchScript; libtorch through tch)
//! and `replay` (the Rerun recording of `bench replay`) are on by default. Built without them
//! (`cargo build --no-default-features`), bench runs the rule baselines and `exec:` planners on
//! every scene format and writes the tables, plots and MCAP playback; a subcommand or planner
//! that needs a feature says which.

mod cli;
mod report;
mod run;
mod scenes;
#[cfg(feature = "learned")]
mod train;

use std::io::IsTerminal;

use anyhow::{Context, Result};
use clap::{CommandFactory, FromArgMatches};

use cli::{Cli, Command};

fn main() -> Result<()> {
    let cli = parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_env("BENCH_LOG").unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    keep_freed_memory();
    if let Some(n) = cli.threads {
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("setting up the thread pool")?;
    }
    #[cfg(feature = "learned")]
    learned::set_torch_threads(cli.threads);
    let cache = cli.cache_dir.clone().unwrap_or_else(scenarios::set::default_cache_dir);
    match cli.command {
        Command::Scenes(cmd) => scenes::scenes(cmd, cache),
        Command::Run(args) => run::run(args, cache),
        Command::Score(args) => scenes::score(args, cache),
        Command::Report(args) => report::report_with(
            &args.dir,
            &reports::ReportOptions { reference: args.reference.clone(), claims: args.claims.clone() },
        ),
        Command::Replay(args) => report::replay(args),
        Command::Merge(args) => report::merge(args),
        Command::Perf(args) => scenes::perf(args, cache),
        #[cfg(feature = "learned")]
        Command::Train(args) => train::train(args, cache),
        #[cfg(feature = "learned")]
        Command::Export(args) => train::export_model(args),
        #[cfg(feature = "learned")]
        Command::Sweep(args) => train::sweep(args, cache),
        #[cfg(not(feature = "learned"))]
        Command::Train(_) | Command::Export(_) | Command::Sweep(_) => anyhow::bail!(
            "`bench train`, `bench export` and `bench sweep` need the learned planners: this bench was built without \
             the `learned` feature (libtorch); build it with `cargo build --features learned` (a default feature)"
        ),
    }
}

/// The parsed command line; `bench run --help` lists the planners of this build's registry.
fn parse() -> Cli {
    let planners = planners::Registry::builtin(&planners::Settings::default())
        .map(|r| r.help())
        .unwrap_or_else(|e| format!("(the registry cannot be listed: {e})"));
    let command = Cli::command().mut_subcommand("run", |run| {
        run.mut_arg("planners", |arg| {
            let about = arg.get_help().map(|h| h.to_string()).unwrap_or_default();
            arg.long_help(format!("{about}\n\n{planners}"))
        })
    });
    Cli::from_arg_matches(&command.get_matches()).unwrap_or_else(|e| e.exit())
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
