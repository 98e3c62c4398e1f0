//! `bench train`, `bench export`, `bench sweep`, and the training of missing checkpoints before
//! `bench run` (feature `learned`). What to train and in which order is `learned::jobs`'s; this
//! module shows the progress.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use learned::jobs::{self, CheckpointRecord, Job};
use learned::{Method, Profile};

use crate::cli::{ExportModelArgs, ModelArgs, RunArgs, SweepArgs, TrainArgs, DEFAULT_KINEMATICS};

/// Before `bench run`: trains the missing or stale checkpoints of the learned planners among
/// `names`, copies their manifests into the run's `training/`, and returns what the run's
/// manifest records of them (and of each TorchScript module file).
pub fn checkpoints_for_run(
    names: &[String],
    seeds: &[u64],
    a: &RunArgs,
    cache: &Path,
) -> Result<Option<harness::manifest::CheckpointRecords>> {
    let methods: Vec<Method> = names.iter().filter_map(|n| Method::from_name(n)).collect();
    let mut records = jobs::CheckpointRecords::new();
    if !methods.is_empty() {
        let profile = Profile::named(&a.model.profile)?;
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
        let todo = jobs::for_run(&a.model.models, &methods, &profile, seeds);
        for j in &todo {
            println!("{} seed {} ({} profile): {}; training it first", j.method.name(), j.seed, profile.name, j.why);
        }
        train_jobs(&todo, &profile, &a.model, cache)?;
        records = jobs::record(&a.model.models, &methods, &profile, seeds, &a.out.join("training"))?;
    }
    // A TorchScript planner is its module file: the run records the file's SHA-256, so results of
    // a file changed under the same name are refused rather than mixed.
    for n in names.iter().filter(|n| n.starts_with(learned::torchscript::PREFIX)) {
        let sha = harness::results::file_sha256(Path::new(&n[learned::torchscript::PREFIX.len()..]))?;
        let per_seed =
            seeds.iter().map(|s| (s.to_string(), CheckpointRecord::Module { module_sha256: sha.clone() })).collect();
        records.insert(n.clone(), per_seed);
    }
    Ok((!records.is_empty()).then_some(records))
}

/// `bench export`: a checkpoint as a TorchScript module.
pub fn export_model(a: ExportModelArgs) -> Result<()> {
    let method = Method::from_name(&a.planner)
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

/// `bench train`.
pub fn train(mut a: TrainArgs, cache: PathBuf) -> Result<()> {
    if a.agents == "reactive" {
        a.model.profile = learned::profile::with_override(&a.model.profile, learned::profile::AGENTS_REACTIVE);
    }
    let profile = Profile::named(&a.model.profile)?;
    let methods: Vec<Method> = if a.planners == "all" {
        learned::METHODS.to_vec()
    } else {
        a.planners
            .split(',')
            .map(|n| {
                Method::from_name(n.trim()).with_context(|| {
                    format!("--planners {n}: `bench train` trains {}", learned::METHODS.map(|m| m.name()).join(", "))
                })
            })
            .collect::<Result<_>>()?
    };
    let seeds = a.seeds.list()?;
    let shard = a.shard.as_deref().map(harness::shard::Shard::parse).transpose()?;
    let in_shard = |key: &str| shard.is_none_or(|s| s.contains(key));
    let (todo, skipped) = jobs::for_train(&a.model.models, &methods, &profile, &seeds, a.force, in_shard);
    for (m, seed) in skipped {
        println!("{} seed {seed}: a matching checkpoint exists; skipped", m.name());
    }
    train_jobs(&todo, &profile, &a.model, &cache)
}

/// Trains each job of `todo` under `profile` (with the BC-perturb they start from, where it is
/// not ready, in [`jobs::schedule`]'s order), with a progress bar, into `--models`.
fn train_jobs(todo: &[Job], profile: &Profile, m: &ModelArgs, cache: &Path) -> Result<()> {
    if todo.is_empty() {
        return Ok(());
    }
    let device = learned::parse_device(&m.device)?;
    let order = jobs::schedule(&m.models, todo, profile);
    for j in order.iter().filter(|j| !todo.contains(j)) {
        println!("bc-perturb seed {}: {}; training it first", j.seed, j.why);
    }
    eprintln!(
        "loading {} training scenes ({}) ...",
        profile.train_scenes + profile.val_scenes,
        learned::checkpoint::data_description(profile)
    );
    let data = learned::checkpoint::training_data(profile, Some(cache))?;
    let mut done: Vec<(Method, f64)> = Vec::new();
    for (k, j) in order.iter().enumerate() {
        let (method, seed) = (j.method, j.seed);
        let left = jobs::time_left_s(&done, &order[k..]).map_or(String::new(), |s| {
            format!(", whole job about {} left", indicatif::HumanDuration(std::time::Duration::from_secs_f64(s)))
        });
        let steps = profile.settings(method).steps;
        let bar = ProgressBar::new(steps as u64);
        bar.set_style(
            ProgressStyle::with_template("{msg:40} [{bar:30}] {pos}/{len} steps, {elapsed} elapsed, ETA {eta}")
                .expect("valid progress template")
                .progress_chars("=> "),
        );
        let label = format!("[{}/{}{left}] {} seed {seed}", k + 1, order.len(), method.name());
        bar.set_message(label.clone());
        let mut last_val = f64::NAN;
        let manifest = learned::jobs::train_and_save(method, profile, seed, &data, &m.models, device, |e| match e {
            learned::validation::TrainEvent::Step { done, loss } => {
                bar.set_position(done as u64);
                bar.set_message(format!("{label} loss {loss:.4} val {last_val:.4}"));
            }
            learned::validation::TrainEvent::Curve(p) => {
                last_val = p.val_loss;
                // Without a terminal the bar is hidden: a line per curve point shows a long
                // job's progress in its log.
                if bar.is_hidden() {
                    let closed_loop = p.closed_loop.as_ref().map_or(String::new(), |c| {
                        format!(
                            ", closed loop: failures {} (D2R {}, front {}, rear {}, side {}), colliding frames {}",
                            c.failures,
                            c.by_kind.d2r,
                            c.by_kind.front,
                            c.by_kind.rear,
                            c.by_kind.side,
                            c.collision_frames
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

/// `bench sweep`: each point of [`learned::profile::sweep_grid`] is a profile with overrides
/// (`cpu+w_entropy=0.7+w_kl=0.3`), whose checkpoints `bench run` trains first, run into
/// `DIR/points/{point}`; then `DIR/sweep.json` and the sweep's report.
pub fn sweep(a: SweepArgs, cache: PathBuf) -> Result<()> {
    let base = Profile::named(&a.model.profile)?;
    if base.name.contains('+') {
        bail!("--profile {}: give the base profile; the sweep adds the overrides", base.name);
    }
    let planner = Method::from_name(&a.planner)
        .with_context(|| format!("--planner {}: `bench sweep` sweeps sac-imkl or sac-exkl", a.planner))?;
    let (points, x) = learned::profile::sweep_grid(planner, &a.w_kl, &a.w_entropy, &a.kl)?;
    let mut index = reports::sweep::Sweep { planner: a.planner.clone(), x: x.to_string(), points: Vec::new() };
    for (k, point) in points.iter().enumerate() {
        let profile = point.profile(&base.name);
        let run_dir = PathBuf::from("points").join(point.label());
        println!("== point {}/{}: {} ({profile})", k + 1, points.len(), point.label().replace(',', ", "));
        crate::run::run(
            RunArgs {
                planners: vec![a.planner.clone()],
                seeds: a.seeds.clone(),
                set: a.set.clone(),
                out: a.out.join(&run_dir),
                kinematics: DEFAULT_KINEMATICS.into(),
                step_budget_s: crate::cli::DEFAULT_STEP_BUDGET_S,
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
            params: point.params.iter().map(|(key, v)| (key.to_string(), *v)).collect(),
            profile,
            run: run_dir,
        });
    }
    let path = a.out.join("sweep.json");
    std::fs::write(&path, serde_json::to_string_pretty(&index)?)
        .with_context(|| format!("writing {}", path.display()))?;
    crate::report::report(&a.out)
}
