//! Sweeps of an RL coefficient (`bench sweep`): one run directory per point under `DIR/points/`,
//! the index `DIR/sweep.json`, and what `bench report DIR` makes of it — `sweep.md`, `sweep.csv`
//! and `plots/sweep.{svg,png}` (each metric against the swept coefficient, mean ± std over seeds,
//! one line per value of the other coefficient), as the SoftCTRL paper's Fig. 6–7.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::ReportError;

/// The index of a sweep, `DIR/sweep.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    /// The planner swept.
    pub planner: String,
    /// The coefficient on the x axis.
    pub x: String,
    /// The points.
    pub points: Vec<SweepPoint>,
}

/// One point of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    /// Its coefficients, e.g. `w_entropy` 0.7 and `w_kl` 0.3.
    pub params: BTreeMap<String, f64>,
    /// The profile its checkpoints were trained under (e.g. `cpu+w_entropy=0.7+w_kl=0.3`).
    pub profile: String,
    /// Its run directory, relative to the sweep's.
    pub run: PathBuf,
}

/// The metrics of a sweep's table and plot: summary key, heading.
pub const SWEEP_METRICS: [(&str, &str); 5] = [
    ("failure", "Failure"),
    ("cl_fail", "CL(≥1)"),
    ("d2r_fail", "D2R(≥4 m)"),
    ("ade_m", "μ_ADE (m)"),
    ("acc_over_2_pct", "ACC(≥2 m/s²) (%)"),
];

/// One point's results: coefficients and (mean, std) of each of [`SWEEP_METRICS`].
pub type PointResult = (BTreeMap<String, f64>, Vec<(f64, f64)>);

/// Points of one line of the sweep plot: (x, per metric (mean, std)).
pub type LinePoints = Vec<(f64, Vec<(f64, f64)>)>;

/// One line of the sweep plot: its label and points.
pub type SweepLine = (String, LinePoints);

/// Reads `DIR/sweep.json` and every point's `summary.json`.
pub fn read(dir: &Path) -> Result<(Sweep, Vec<PointResult>), ReportError> {
    let path = dir.join("sweep.json");
    let bad = |path: &Path, what: String| ReportError::Invalid { path: path.to_path_buf(), what };
    let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Io { path: path.clone(), source })?;
    let sweep: Sweep = serde_json::from_str(&text).map_err(|e| bad(&path, format!("not a sweep index: {e}")))?;
    let mut results = Vec::new();
    for p in &sweep.points {
        let run = dir.join(&p.run);
        let summary = harness::experiment::read_summary(&run).map_err(|e| ReportError::Run(e.to_string()))?;
        let values = SWEEP_METRICS
            .iter()
            .map(|(k, _)| match summary.metric(&sweep.planner, k).filter(|o| o.mean.is_finite()) {
                Some(o) => Ok((o.mean, o.std.unwrap_or(0.0))),
                None => Err(bad(&run.join("summary.json"), format!("no {k} for {}", sweep.planner))),
            })
            .collect::<Result<Vec<_>, _>>()?;
        results.push((p.params.clone(), values));
    }
    Ok((sweep, results))
}

/// The sweep as a markdown table and as CSV.
pub fn tables(sweep: &Sweep, results: &[PointResult]) -> (String, String) {
    let keys: Vec<&String> = results.first().map(|r| r.0.keys().collect()).unwrap_or_default();
    let mut md = format!("# Sweep of {} (mean ± std over seeds)\n\n|", sweep.planner);
    let mut csv = String::new();
    for k in &keys {
        md += &format!(" {k} |");
        csv += &format!("{k},");
    }
    for (k, h) in SWEEP_METRICS {
        md += &format!(" {h} |");
        csv += &format!("{k}_mean,{k}_std,");
    }
    csv.pop();
    md += "\n|";
    md += &"--:|".repeat(keys.len() + SWEEP_METRICS.len());
    md += "\n";
    csv += "\n";
    for (params, values) in results {
        md += "|";
        for v in params.values() {
            md += &format!(" {v} |");
            csv += &format!("{v},");
        }
        for (m, s) in values {
            md += &format!(" {m:.2} ± {s:.2} |");
            csv += &format!("{m},{s},");
        }
        csv.pop();
        md += "\n";
        csv += "\n";
    }
    (md, csv)
}

/// The lines of the plot: for each value of the coefficients other than x (a label), the points
/// (x, per metric (mean, std)), in order of x.
pub fn series(sweep: &Sweep, results: &[PointResult]) -> Vec<SweepLine> {
    let mut lines: BTreeMap<String, LinePoints> = BTreeMap::new();
    for (params, values) in results {
        let label: Vec<String> =
            params.iter().filter(|(k, _)| **k != sweep.x).map(|(k, v)| format!("{k} = {v}")).collect();
        let x = params.get(&sweep.x).copied().unwrap_or(0.0);
        lines.entry(label.join(", ")).or_default().push((x, values.clone()));
    }
    let mut out: Vec<_> = lines.into_iter().collect();
    for (_, pts) in &mut out {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    out
}

/// `bench report DIR` for a sweep: `sweep.md`, `sweep.csv`, `plots/sweep.{svg,png}`.
pub fn report(dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let (sweep, results) = read(dir)?;
    let (md, csv) = tables(&sweep, &results);
    let mut wrote = Vec::new();
    crate::write(dir.join("sweep.md"), &md, &mut wrote)?;
    crate::write(dir.join("sweep.csv"), &csv, &mut wrote)?;
    match crate::plots::write_sweep_plot(dir, &sweep, &series(&sweep, &results))? {
        Ok(files) => wrote.extend(files),
        Err(why) => tracing::warn!("plots skipped: {why}"),
    }
    Ok(wrote)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_group_into_lines_by_the_other_coefficient_in_order_of_x() {
        let sweep = Sweep { planner: "sac-imkl".into(), x: "w_kl".into(), points: vec![] };
        let p = |we: f64, wk: f64, f: f64| {
            (BTreeMap::from([("w_entropy".to_string(), we), ("w_kl".to_string(), wk)]), vec![(f, 1.0); 5])
        };
        let results = vec![p(0.7, 0.5, 3.0), p(0.7, 0.1, 1.0), p(0.3, 0.1, 7.0)];
        let s = series(&sweep, &results);
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].0, "w_entropy = 0.3");
        assert_eq!(s[1].0, "w_entropy = 0.7");
        assert_eq!(s[1].1.iter().map(|p| p.0).collect::<Vec<_>>(), vec![0.1, 0.5]);
        assert_eq!(s[1].1[1].1[0], (3.0, 1.0));
        let (md, csv) = tables(&sweep, &results);
        assert!(md.contains("| 0.7 | 0.5 | 3.00 ± 1.00 |"), "{md}");
        assert_eq!(csv.lines().count(), 4);
        assert!(csv.starts_with("w_entropy,w_kl,failure_mean,failure_std,"), "{csv}");
    }
}
