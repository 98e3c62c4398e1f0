//! `bench scenes …`, `bench score` and `bench perf`: scene sets, one trajectory's metrics, and
//! the closed loop's throughput.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use scenarios::{stats, store, SceneSet};

use crate::cli::{PerfArgs, ScenesCommand, ScoreArgs, SetArgs};

/// The scene set of `--set`/`--input` (and `--format`, `--map`, `--meta`).
fn resolve(args: &SetArgs, cache: PathBuf) -> Result<SceneSet> {
    match (&args.set, &args.input) {
        (Some(split), None) => Ok(SceneSet::named(split.name(), args.count, (!args.no_cache).then_some(cache))?),
        (None, Some(path)) => {
            let set = match args.format.as_deref() {
                None => SceneSet::from_source(&path.to_string_lossy()),
                Some(format) => SceneSet::with_format(format, path)?,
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

/// `bench scenes generate|stats|export|import|render`.
pub fn scenes(cmd: ScenesCommand, cache: PathBuf) -> Result<()> {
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

/// `bench score`: the metrics of a trajectory file on one scene.
pub fn score(a: ScoreArgs, cache: PathBuf) -> Result<()> {
    let scene = SceneSet::named(&a.scenes, None, Some(cache))?.scene(a.scene)?;
    let poses = harness::score::read_trajectory(&a.trajectory, &scene)?;
    let mode = harness::agents::AgentMode::parse(&a.agents).expect("clap checked the value");
    let report = harness::score::score_trajectory(&scene, mode, &poses);
    if a.json {
        // Through a JSON value, whose keys print in order.
        println!("{}", serde_json::to_value(&report)?);
    } else {
        let m = &report.summary.metrics;
        println!(
            "scene {} ({} frames): failure {} (D2R≥4 m: {}), ADE {:.2} m, D2R mean {:.2} m, colliding frames {} \
             ({} at fault), off-road frames {}, TTC under threshold {} frames",
            report.summary.scene_id,
            m.frames,
            report.summary.failure,
            m.d2r_fail,
            m.ade_m,
            m.d2r_mean_m,
            m.cl_frames(),
            m.at_fault_frames,
            m.off_road_frames,
            m.ttc_frames
        );
    }
    Ok(())
}

/// `bench perf`: the throughput layers of [`harness::perf`] at the current thread count.
pub fn perf(a: PerfArgs, cache: PathBuf) -> Result<()> {
    let set = SceneSet::named(&a.set.scenes, a.set.count, Some(cache))?;
    let scenes = set.load_all()?;
    if scenes.is_empty() {
        bail!("the scene set {} is empty", set.name());
    }
    let layers = a
        .layers
        .iter()
        .map(|n| {
            harness::perf::PerfLayer::from_name(n)
                .with_context(|| format!("unknown perf layer {n:?} (the layers are sim, reactive, obs, inference)"))
        })
        .collect::<Result<Vec<_>>>()?;
    let options = harness::perf::PerfOptions { layers, min_passes: a.passes };
    #[cfg(feature = "learned")]
    let workload = learned::perf::workload;
    #[cfg(not(feature = "learned"))]
    let workload = |_| None;
    let r = harness::perf::measure(&scenes, &options, &workload)?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("{} scenes, {} scene-steps, {} thread(s) of {} core(s):", r.scenes, r.scene_steps, r.threads, r.cores);
        let line = |what: &str, rate: Option<f64>| match rate {
            Some(v) => println!("  {what:<16} {v:>12.0} steps/s ({:.0} per thread)", v / r.threads as f64),
            None => println!("  {what:<16} {:>12} (not measured)", "-"),
        };
        line("simulation", r.sim_steps_per_s);
        line("  lockstep alone", r.sim_lockstep_steps_per_s);
        line("reactive agents", r.reactive_steps_per_s);
        line("  lockstep alone", r.reactive_lockstep_steps_per_s);
        line("+ observations", r.obs_steps_per_s);
        line("+ cpu backbone", r.inference_steps_per_s);
    }
    Ok(())
}
