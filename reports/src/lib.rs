//! # reports — what a researcher takes away from bench
//!
//! - [`report`]: `bench report DIR` — `summary.json` (plain Rust, `harness::summary`), then the
//!   tables of the paper from the unit files with polars ([`aggregate`], [`tables`]): markdown,
//!   LaTeX (booktabs, with a standalone wrapper) and CSV.
//! - [`scene_svg`]: a top view of a scene as SVG: lanes, crosswalks, stop lines, the agents of one
//!   frame coloured by kind, and the logged ego path.
pub mod aggregate;
mod scene_svg;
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

/// Writes the report of the finished run in `dir`: `summary.json`, `tables.md`, `tables.tex`
/// (with `tables-standalone.tex`), `tables.csv`. Returns the files written, in order.
pub fn report(dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    harness::experiment::summarise_dir(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    let mut wrote = vec![dir.join("summary.json")];
    let agg = aggregate::aggregate(dir)?;
    write(dir.join("tables.md"), &tables::markdown(&agg), &mut wrote)?;
    write(dir.join("tables.tex"), &tables::latex(&agg), &mut wrote)?;
    write(dir.join("tables-standalone.tex"), tables::LATEX_WRAPPER, &mut wrote)?;
    write(dir.join("tables.csv"), &tables::csv(&agg), &mut wrote)?;
    Ok(wrote)
}
