//! # reports — what a researcher takes away from bench
//!
//! - [`report`]: `bench report DIR` — `summary.json` (plain Rust, `harness::summary`), then the
//!   tables of the paper from the unit files with polars ([`aggregate`], [`tables`]): markdown,
//!   LaTeX (booktabs, with a standalone wrapper) and CSV.
//! - [`compare`]: every planner against a reference, paired by (seed, scene), with bootstrap
//!   intervals, permutation p-values (Holm-corrected) and verdicts: `compare.md/.tex/.csv`;
//!   [`claims`]: a paper's claims decided by such comparisons: `claims.md`. The intervals of
//!   `summary.json` (`harness::summary`, computed with the `stats` crate) also go into the tables.
//! - [`profiles`]: performance profiles (the share of runs at or under each threshold of
//!   failures, ADE and D2R, with bootstrap bands): `profiles.csv`.
//! - [`plots`]: failures with error bars, action distributions against the logs, the worst units'
//!   speed and acceleration, the paired differences and the profiles, as SVG and PNG under
//!   `DIR/plots/`.
//! - [`replay()`]: `bench replay DIR --worst K` — the worst units as Rerun recordings in one
//!   `.rrd` ([`replay`] module) and, with `--mcap`, as MCAP for Foxglove ([`foxglove`]).
//! - [`sweep`]: `bench sweep` directories: the table and plot of a coefficient sweep.
//! - [`scene_svg`]: a top view of a scene as SVG: lanes, crosswalks, stop lines, the agents of one
//!   frame coloured by kind, and the logged ego path.
pub mod aggregate;
pub mod claims;
pub mod compare;
pub mod foxglove;
pub mod plots;
pub mod profiles;
pub mod replay;
#[cfg(feature = "replay")]
mod rerun_rrd;
mod scene_svg;
pub mod sweep;
pub mod tables;

use std::path::{Path, PathBuf};

pub use scene_svg::{scene_svg, SvgOptions};

/// Errors of a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A result file is not what a finished run writes.
    #[error("{path}: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// The run directory cannot be summarised (missing units, bad manifest).
    #[error("{0}")]
    Run(String),
}

fn write(path: PathBuf, text: &str, wrote: &mut Vec<PathBuf>) -> Result<(), ReportError> {
    std::fs::write(&path, text).map_err(|source| ReportError::Io { path: path.clone(), source })?;
    wrote.push(path);
    Ok(())
}

/// Choices of a report beyond the run itself.
#[derive(Clone, Debug, Default)]
pub struct ReportOptions {
    /// The reference of `compare.*` ([`compare::default_reference`] where `None`).
    pub reference: Option<String>,
    /// A claims file to check instead of the SoftCTRL paper's ([`claims::SOFTCTRL`]).
    pub claims: Option<PathBuf>,
}

/// Writes the report of the finished run in `dir` with the default options ([`report_with`]).
pub fn report(dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    report_with(dir, &ReportOptions::default())
}

/// Writes the report of the finished run in `dir`: `summary.json`, `tables.md`, `tables.tex`
/// (with `tables-standalone.tex`), `tables.csv`, `compare.md/.tex/.csv` (where a planner other
/// than the reference ran), `profiles.csv`, `claims.md`, and the plots. Returns the files written, in order.
pub fn report_with(dir: &Path, options: &ReportOptions) -> Result<Vec<PathBuf>, ReportError> {
    if dir.join("sweep.json").exists() {
        return sweep::report(dir);
    }
    if !dir.join("manifest.json").exists() {
        return Err(ReportError::Run(format!("{}: not a run directory (no manifest.json)", dir.display())));
    }
    let claim_set = match &options.claims {
        None => claims::parse(claims::SOFTCTRL).map_err(|e| ReportError::Run(format!("the built-in claims: {e}")))?,
        Some(path) => std::fs::read_to_string(path)
            .map_err(|source| ReportError::Io { path: path.clone(), source })
            .and_then(|text| {
                claims::parse(&text).map_err(|e| ReportError::Invalid { path: path.clone(), what: e.to_string() })
            })?,
    };
    let _lock = harness::experiment::RunLock::acquire(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    let (summary, run) = harness::experiment::summarise_run(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    let mut wrote = vec![dir.join("summary.json")];
    let mut agg = aggregate::aggregate(dir)?;
    agg.attach_intervals(&summary);
    write(dir.join("tables.md"), &tables::markdown(&agg), &mut wrote)?;
    write(dir.join("tables.tex"), &tables::latex(&agg), &mut wrote)?;
    write(dir.join("tables-standalone.tex"), tables::LATEX_WRAPPER, &mut wrote)?;
    write(dir.join("tables.csv"), &tables::csv(&agg), &mut wrote)?;
    let reference = match &options.reference {
        Some(r) => Some(r.clone()),
        None => compare::default_reference(&run.planners),
    };
    let comparison =
        reference.map(|r| compare::compare(&run, &r)).transpose().map_err(|e| ReportError::Run(e.to_string()))?;
    if let Some(c) = comparison.as_ref().filter(|c| !c.rows.is_empty()) {
        write(dir.join("compare.md"), &compare::markdown(c), &mut wrote)?;
        write(dir.join("compare.tex"), &compare::latex(c), &mut wrote)?;
        write(dir.join("compare.csv"), &compare::csv(c), &mut wrote)?;
    }
    let profiles = profiles::profiles(&run, &profiles::metrics());
    write(dir.join("profiles.csv"), &profiles::csv(&profiles), &mut wrote)?;
    let checked = claims::check(&run, &claim_set);
    let scenes = run.units.first().map_or(0, |u| u.2.len());
    write(dir.join("claims.md"), &claims::markdown(&claim_set, &checked, scenes, run.seeds.len()), &mut wrote)?;
    match plots::write_plots(dir, &agg, comparison.as_ref(), &profiles)? {
        Ok(files) => wrote.extend(files),
        Err(why) => tracing::warn!("plots skipped: {why}"),
    }
    Ok(wrote)
}

/// Writes `DIR/worst.rrd` (one Rerun recording per unit; with the `replay` feature, a default
/// one) and a still of each unit (`DIR/worst/{unit}.svg`, at its first colliding frame) for the
/// `k` worst units of the run in `dir`, and the same units as MCAP to `mcap` when given. Returns
/// the units and the files written, the recording first where there is one.
pub fn replay(
    dir: &Path,
    k: usize,
    mcap: Option<&Path>,
) -> Result<(Vec<replay::WorstUnit>, Vec<PathBuf>), ReportError> {
    let units = replay::worst_units(dir, k)?;
    let scenes = replay::scenes_of(dir, &units)?;
    let mode = replay::run_agent_mode(dir)?;
    let frames = units
        .iter()
        .map(|u| {
            let mut sim = replay::sim_frames(dir, &u.planner, u.seed, u.scene_index)?;
            replay::with_simulated_agents(mode, &scenes[&u.scene_index], &mut sim);
            Ok(sim)
        })
        .collect::<Result<Vec<_>, ReportError>>()?;
    let mut wrote = Vec::new();
    #[cfg(feature = "replay")]
    {
        let rrd = dir.join("worst.rrd");
        rerun_rrd::write_rrd(&rrd, &units, &scenes, &frames)?;
        wrote.push(rrd);
    }
    // A still of each unit at its first colliding frame (else its farthest from the log).
    let stills = dir.join("worst");
    std::fs::create_dir_all(&stills).map_err(|source| ReportError::Io { path: stills.clone(), source })?;
    for (u, sim) in units.iter().zip(&frames) {
        let frame = sim.collision.iter().position(Option::is_some).unwrap_or_else(|| {
            (0..sim.d2r_m.len()).max_by(|a, b| sim.d2r_m[*a].total_cmp(&sim.d2r_m[*b])).unwrap_or(0)
        });
        let opts = SvgOptions {
            frame,
            half_view_m: 40.0,
            sim_ego: sim.position.iter().copied().zip(sim.yaw_rad.iter().copied()).collect(),
            sim_agents: sim.agents.as_ref().and_then(|a| a.get(frame).cloned()),
            ..Default::default()
        };
        let path = stills.join(format!("{}.svg", u.name()));
        std::fs::write(&path, scene_svg(&scenes[&u.scene_index], &opts))
            .map_err(|source| ReportError::Io { path: path.clone(), source })?;
        wrote.push(path);
    }
    if let Some(path) = mcap {
        foxglove::write_mcap(path, &units, &scenes, &frames)?;
        wrote.push(path.to_path_buf());
    }
    Ok((units, wrote))
}
