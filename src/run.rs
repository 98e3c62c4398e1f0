//! `bench run`: planners in closed loop over a scene set and seeds, then the report.

use std::path::PathBuf;

use anyhow::{bail, Result};
use indicatif::{ProgressBar, ProgressStyle};
use scenarios::{stats, SceneSet};

use crate::cli::{ModelArgs, RunArgs};

/// Exit status of a `bench run` that finished and reported, but in which some planner failed
/// some scene (an error, a panic, a non-finite plan, over the step budget): scripts can tell it
/// from success (0) and from a run that could not be done (1).
const EXIT_PLANNER_ERRORS: i32 = 3;

/// bench's registry with the settings of `--profile`, `--models`, `--device` and the budget.
pub fn registry(m: &ModelArgs, step_budget: std::time::Duration) -> Result<planners::Registry> {
    Ok(planners::Registry::builtin(&planners::Settings {
        models: m.models.clone(),
        profile: m.profile.clone(),
        device: m.device.clone(),
        step_budget,
    })?)
}

/// `bench run`.
pub fn run(a: RunArgs, cache: PathBuf) -> Result<()> {
    let step_budget = planners::exec::wait_from_secs("--step-budget-s", a.step_budget_s)?;
    let mut registry = registry(&a.model, step_budget)?;
    let mut names = Vec::new();
    for value in &a.planners {
        for n in registry.expand(value)? {
            if !names.contains(&n) {
                names.push(n);
            }
        }
    }
    if names.is_empty() {
        bail!("--planners names no planner");
    }
    // `exec:` planners are tabulated under the names they give in their handshakes.
    let wait = planners::exec::answer_wait(step_budget)?;
    for note in registry.name_exec_planners(&mut names, wait) {
        eprintln!("{note}");
    }
    let seeds = a.seeds.list()?;
    // Fail on a planner that cannot be built before loading scenes.
    let built = names.iter().map(|n| registry.create(n)).collect::<Result<Vec<_>, _>>()?;
    let run_once = harness::experiment::declared_deterministic(&built);
    drop(built);
    let limits = harness::kinematics::KinematicLimits::from_name(&a.kinematics).expect("clap checked the value");
    let set = SceneSet::named(&a.set.scenes, a.set.count, Some(cache.clone()))?;
    let scenes = set.load_all()?;
    if scenes.is_empty() {
        bail!("the scene set {} is empty", set.name());
    }
    // Learned planners use the checkpoints of each seed; missing or stale ones are trained first.
    #[cfg(feature = "learned")]
    let checkpoints = crate::train::checkpoints_for_run(&names, &seeds, &a, &cache)?;
    #[cfg(not(feature = "learned"))]
    let checkpoints = None;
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
            (Some(s), _) => Some(harness::shard::Shard::parse(s)?),
            (None, Some(n)) => Some(harness::shard::Shard::from_env(n, |k| std::env::var(k).ok())?),
            (None, None) => None,
        },
        checkpoints,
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
    // Without a terminal the bar is hidden: a line per unit started, and one per tenth of the
    // work, show a long run's progress in its log (a Slurm job's, say).
    let started = std::time::Instant::now();
    let mut tenths_said = 0;
    let summary = harness::experiment::run(
        &spec,
        &|n| registry.create(n),
        |name, seed, status| {
            let verb = if *status == harness::experiment::UnitStatus::Resumed { "resumed" } else { "running" };
            bar.set_message(format!("{verb} {name} seed {seed}"));
            if bar.is_hidden() && *status != harness::experiment::UnitStatus::Resumed {
                eprintln!("{verb} {name} seed {seed}");
            }
        },
        |n| {
            bar.set_position(n as u64);
            let tenths = (n * 10).checked_div(total).unwrap_or(10);
            if bar.is_hidden() && tenths > tenths_said {
                tenths_said = tenths;
                eprintln!("{}0 % of {total} scene-frames, {:.0} s", tenths, started.elapsed().as_secs_f64());
            }
        },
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
    print!("{}", harness::summary::console_table(&summary.planners, &names));
    let failures = summary.planner_failures.len();
    crate::report::report(&a.out)?;
    if failures > 0 {
        eprintln!(
            "{failures} scene(s) failed in the planner (counted as failed scenes, marked † in the tables); \
             see planner_failures in summary.json"
        );
        std::process::exit(EXIT_PLANNER_ERRORS);
    }
    Ok(())
}
