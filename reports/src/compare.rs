//! Paired comparisons of every planner against a reference (`compare.md`, `.tex`, `.csv`).
//!
//! Two planners that ran the same scenes with the same seeds are compared scene by scene: the
//! difference of their per-scene values at each (seed, scene) ([`harness::summary::scene_value`]),
//! its mean with a hierarchical bootstrap interval, a sign-flip permutation p-value, Holm's
//! correction over every comparison of the table, and a verdict at 5 %. Counts and indicators
//! are shown per set (the mean difference per scene times the number of scenes, as the tables
//! count them); means per scene as they are. Lower is better for every metric. A comparison
//! that finds no difference says how many seeds the observed per-seed effect and spread would
//! need for 80 % power.
//!
//! A planner whose seeds gave identical results (deterministic) is one measurement: it is paired
//! at each seed of the other planner with its one run, and two such planners are compared over
//! the scenes of one seed.

use harness::experiment::FinishedRun;
use harness::results::SceneRow;
use harness::summary::scene_value;
use rayon::prelude::*;
use stats::paired::{compare as paired, compare_all, holm, seeds_needed, Paired, SeedsNeeded};

use crate::tables::REFERENCE_PLANNER;

/// The level of the tests and intervals.
pub const ALPHA: f64 = 0.05;
/// The power a number of seeds is sought for.
pub const POWER: f64 = 0.8;
/// The most seeds a power estimate tries.
pub const MAX_SEEDS: usize = 1000;
/// The seed of the bootstrap and permutation draws.
pub const COMPARE_SEED: u64 = 0x0C04_DA2E;

/// One compared metric: its per-scene key, its header, and whether it is shown per set (a count
/// or indicator) or per scene (a mean).
pub struct CompareMetric {
    /// Key for [`scene_value`].
    pub key: &'static str,
    /// Header in markdown and CSV.
    pub header: &'static str,
    /// Shown as a count over the set (scaled by the number of scenes).
    pub per_set: bool,
}

/// The metrics of the comparison table, in column order.
pub const METRICS: [CompareMetric; 6] = [
    CompareMetric { key: "failure", header: "Failure", per_set: true },
    CompareMetric { key: "cl_any", header: "CL(≥1)", per_set: true },
    CompareMetric { key: "d2r_fail", header: "D2R(≥4 m)", per_set: true },
    CompareMetric { key: "passive", header: "passive", per_set: true },
    CompareMetric { key: "ade_m", header: "μ_ADE (m)", per_set: false },
    CompareMetric { key: "acc_abs_mean_mps2", header: "μ_ACC (m/s²)", per_set: false },
];

/// What a comparison concludes at [`ALPHA`] after Holm's correction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Lower than the reference.
    Better,
    /// Higher than the reference.
    Worse,
    /// No difference shown.
    NoDifference,
}

impl Verdict {
    /// As the tables write it.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Better => "better",
            Verdict::Worse => "worse",
            Verdict::NoDifference => "no difference",
        }
    }
}

/// One (planner, metric) comparison.
#[derive(Clone, Debug)]
pub struct Cell {
    /// The paired statistics (per scene).
    pub paired: Paired,
    /// Holm-adjusted p-value over the table.
    pub p_holm: f64,
    /// The verdict.
    pub verdict: Verdict,
    /// Seeds the observed effect would need for [`POWER`] (for a finding of no difference).
    pub seeds_needed: SeedsNeeded,
    /// The factor shown values are scaled by (the number of scenes, or 1).
    pub scale: f64,
}

/// The comparison table.
#[derive(Clone, Debug)]
pub struct Comparison {
    /// The reference planner.
    pub reference: String,
    /// Scenes per seed.
    pub scenes: usize,
    /// Seeds of the run.
    pub seeds: usize,
    /// Rows: each planner with a cell per [`METRICS`] entry.
    pub rows: Vec<(String, Vec<Cell>)>,
}

/// The default reference of a run: `bc-perturb` where it ran, else `idm`, else the first
/// planner that is not `log-replay`.
pub fn default_reference(planners: &[String]) -> Option<String> {
    ["bc-perturb", "idm"]
        .iter()
        .find(|p| planners.iter().any(|q| q == *p))
        .map(|p| p.to_string())
        .or_else(|| planners.iter().find(|p| *p != REFERENCE_PLANNER).cloned())
}

/// The rows of `planner` per seed; one set where its seeds are identical (a deterministic
/// planner is one measurement).
pub(crate) fn seed_rows<'a>(run: &'a FinishedRun, planner: &str) -> Option<Vec<&'a [SceneRow]>> {
    let own: Vec<&[SceneRow]> = run.seeds.iter().filter_map(|s| run.rows(planner, *s)).collect();
    match own.len() {
        0 => None,
        _ if run.deterministic.iter().any(|p| p == planner) => Some(own[..1].to_vec()),
        _ => Some(own),
    }
}

/// `diffs[s][i]`: `planner` minus `reference` at seed `s`, scene `i` (matched by scene index),
/// for per-scene `key`. Where one of the two is deterministic it is paired with each seed of
/// the other; where both are, there is one seed.
pub fn differences(run: &FinishedRun, planner: &str, reference: &str, key: &str) -> Option<Vec<Vec<f64>>> {
    let (mut a, mut b) = (seed_rows(run, planner)?, seed_rows(run, reference)?);
    if a.len() == 1 && b.len() > 1 {
        a = vec![a[0]; b.len()];
    } else if b.len() == 1 && a.len() > 1 {
        b = vec![b[0]; a.len()];
    }
    Some(
        a.iter()
            .zip(&b)
            .map(|(ra, rb)| {
                ra.iter()
                    .map(|x| {
                        rb.iter()
                            .find(|y| y.scene_index == x.scene_index)
                            .map_or(f64::NAN, |y| scene_value(x, key) - scene_value(y, key))
                    })
                    .collect()
            })
            .collect(),
    )
}

/// The paired statistics of `planner` against `reference` on `key` (bootstrap and permutations
/// at [`stats::RESAMPLES`] and [`stats::PERMUTATIONS`]).
pub fn pair(run: &FinishedRun, planner: &str, reference: &str, key: &str) -> Option<Paired> {
    let d = differences(run, planner, reference, key)?;
    Some(paired(&d, stats::RESAMPLES, stats::PERMUTATIONS, COMPARE_SEED, 1.0 - ALPHA))
}

/// The verdict of a paired result with its adjusted p-value.
pub fn verdict(p: &Paired, p_adjusted: f64) -> Verdict {
    if p_adjusted.is_nan() || p_adjusted >= ALPHA {
        Verdict::NoDifference
    } else if p.mean_diff < 0.0 {
        Verdict::Better
    } else {
        Verdict::Worse
    }
}

/// Why a run cannot be compared.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CompareError {
    /// The reference planner did not run.
    #[error("the reference planner `{reference}` is not in the run (it has {planners:?})")]
    NoReference {
        /// The planner asked for.
        reference: String,
        /// The planners of the run.
        planners: Vec<String>,
    },
    /// A planner has no rows at some seed of the reference.
    #[error("{planner} has no rows to pair")]
    NoRows {
        /// The planner.
        planner: String,
    },
}

/// Every planner of `run` but the reference and `log-replay`, against `reference`.
pub fn compare(run: &FinishedRun, reference: &str) -> Result<Comparison, CompareError> {
    if !run.planners.iter().any(|p| p == reference) {
        return Err(CompareError::NoReference { reference: reference.into(), planners: run.planners.clone() });
    }
    let scenes = run.units.first().map_or(0, |u| u.2.len());
    let others: Vec<&String> = run.planners.iter().filter(|p| *p != reference && *p != REFERENCE_PLANNER).collect();
    // Planners in parallel, each with one set of bootstrap draws for all its metrics.
    let raw: Vec<(String, Vec<Paired>)> = others
        .par_iter()
        .map(|p| {
            let diffs = METRICS.iter().map(|m| differences(run, p, reference, m.key)).collect::<Option<Vec<_>>>();
            let diffs = diffs.ok_or_else(|| CompareError::NoRows { planner: (*p).clone() })?;
            let cells = compare_all(&diffs, stats::RESAMPLES, stats::PERMUTATIONS, COMPARE_SEED, 1.0 - ALPHA);
            Ok(((*p).clone(), cells))
        })
        .collect::<Result<_, CompareError>>()?;
    let all_p: Vec<f64> = raw.iter().flat_map(|(_, c)| c.iter().map(|x| x.p_value)).collect();
    let adjusted = holm(&all_p);
    let mut k = 0;
    let rows = raw
        .into_iter()
        .map(|(name, cells)| {
            let cells = cells
                .into_iter()
                .zip(&METRICS)
                .map(|(paired, m)| {
                    let p_holm = adjusted[k];
                    k += 1;
                    let verdict = verdict(&paired, p_holm);
                    let seeds_needed = if verdict == Verdict::NoDifference {
                        seeds_needed(&paired.per_seed, ALPHA, POWER, MAX_SEEDS)
                    } else {
                        SeedsNeeded::Unknown
                    };
                    Cell { paired, p_holm, verdict, seeds_needed, scale: if m.per_set { scenes as f64 } else { 1.0 } }
                })
                .collect();
            (name, cells)
        })
        .collect();
    Ok(Comparison { reference: reference.to_string(), scenes, seeds: run.seeds.len(), rows })
}

fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.2}")
    } else {
        "–".into()
    }
}

/// A p-value as the tables write it.
pub(crate) fn p_text(p: f64) -> String {
    if !p.is_finite() {
        "–".into()
    } else if p < 0.001 {
        "<0.001".into()
    } else {
        format!("{p:.3}")
    }
}

/// "Δ [lo, hi]" of a cell, scaled.
fn diff_text(c: &Cell) -> String {
    let s = c.scale;
    match c.paired.interval {
        Some(i) => format!("{} [{}, {}]", num(c.paired.mean_diff * s), num(i.lo * s), num(i.hi * s)),
        None => num(c.paired.mean_diff * s),
    }
}

fn seeds_text(n: SeedsNeeded) -> String {
    match n {
        SeedsNeeded::Seeds(k) => k.to_string(),
        SeedsNeeded::MoreThan(k) => format!(">{k}"),
        SeedsNeeded::Unknown => "–".into(),
    }
}

fn caption(c: &Comparison) -> String {
    format!(
        "Each planner against {} on the same {} scenes and {} seed{}, paired by (seed, scene): the mean difference \
         (planner − {}; counts per {} scenes, means per scene) with its 95 % hierarchical bootstrap interval, the \
         Holm-corrected p-value of a sign-flip permutation test, and the verdict at 5 %. Lower is better. P(better): \
         the probability of improvement in failures (a random (seed, scene) where the planner fails less than the \
         reference; ties count half), with its interval.",
        c.reference,
        c.scenes,
        c.seeds,
        if c.seeds == 1 { "" } else { "s" },
        c.reference,
        c.scenes
    )
}

/// The comparison as markdown: the table, then the inconclusive comparisons with the seeds
/// each would need.
pub fn markdown(c: &Comparison) -> String {
    let mut out = format!("**{}**\n\n| Planner |", caption(c));
    for m in &METRICS {
        out.push_str(&format!(" Δ {} | p | verdict |", m.header));
    }
    out.push_str(" P(better) |\n|:--|");
    out.push_str(&"--:|--:|:--|".repeat(METRICS.len()));
    out.push_str("--:|\n");
    for (name, cells) in &c.rows {
        out.push_str(&format!("| {} |", name.replace('|', "\\|")));
        for cell in cells {
            out.push_str(&format!(" {} | {} | {} |", diff_text(cell), p_text(cell.p_holm), cell.verdict.as_str()));
        }
        let f = &cells[0].paired;
        match f.prob_improvement_interval {
            Some(i) => out.push_str(&format!(" {} [{}, {}] |\n", num(f.prob_improvement), num(i.lo), num(i.hi))),
            None => out.push_str(&format!(" {} |\n", num(f.prob_improvement))),
        }
    }
    let pending: Vec<String> = c
        .rows
        .iter()
        .flat_map(|(name, cells)| {
            cells.iter().zip(&METRICS).filter(|(x, _)| x.verdict == Verdict::NoDifference).map(move |(x, m)| {
                format!(
                    "| {} | {} | {} | {} |",
                    name.replace('|', "\\|"),
                    m.header,
                    diff_text(x),
                    seeds_text(x.seeds_needed)
                )
            })
        })
        .collect();
    if !pending.is_empty() {
        out.push_str(&format!(
            "\n**No difference shown: the seeds a paired t test over seeds would need to find the observed effect \
             with {:.0} % power at 5 %, taking the per-seed mean differences' mean and spread as the truth (– where \
             there is no spread or fewer than two seeds).**\n\n| Planner | metric | Δ [95 %] | seeds |\n|:--|:--|--:|--:|\n",
            100.0 * POWER
        ));
        for line in pending {
            out.push_str(&line);
            out.push('\n');
        }
    }
    out
}

fn tex(s: &str) -> String {
    s.replace('\\', r"\textbackslash{}")
        .replace('_', r"\_")
        .replace('%', r"\%")
        .replace('&', r"\&")
        .replace('#', r"\#")
        .replace('≥', r"$\geq$")
        .replace('μ', r"$\mu$")
        .replace('²', r"$^2$")
        .replace('–', "--")
        .replace('−', "$-$")
}

/// The comparison as a LaTeX table (booktabs): one row per planner, the difference with its
/// interval and the verdict per metric.
pub fn latex(c: &Comparison) -> String {
    let mut out = String::from(
        "% Written by `bench report`. Needs \\usepackage{booktabs}.\n\\begin{table}[t]\n\\centering\n\\small\n",
    );
    out.push_str(&format!("\\caption{{{}}}\n\\label{{tab:bench-compare}}\n", tex(&caption(c))));
    out.push_str(&format!("\\begin{{tabular}}{{l{}r}}\n\\toprule\nPlanner", "r".repeat(METRICS.len())));
    for m in &METRICS {
        out.push_str(&format!(" & $\\Delta$ {}", tex(m.header)));
    }
    out.push_str(" & P(better) \\\\\n\\midrule\n");
    for (name, cells) in &c.rows {
        out.push_str(&tex(name));
        for cell in cells {
            let mark = match cell.verdict {
                Verdict::Better => "$^{\\downarrow}$",
                Verdict::Worse => "$^{\\uparrow}$",
                Verdict::NoDifference => "",
            };
            out.push_str(&format!(" & {}{mark}", tex(&diff_text(cell))));
        }
        out.push_str(&format!(" & {} \\\\\n", num(cells[0].paired.prob_improvement)));
    }
    out.push_str(
        "\\bottomrule\n\\end{tabular}\n\n\\smallskip\\footnotesize $\\downarrow$: better, $\\uparrow$: worse than the \
         reference at 5\\,\\% (Holm-corrected sign-flip test); unmarked: no difference shown.\n\\end{table}\n",
    );
    out
}

/// The comparison as CSV, one row per (planner, metric), at full precision and per scene (not
/// scaled): `planner,reference,metric,mean_diff,lo,hi,p,p_holm,verdict,prob_improvement,poi_lo,poi_hi,seeds_needed,scenes,seeds`.
pub fn csv(c: &Comparison) -> String {
    let mut out = String::from(
        "planner,reference,metric,mean_diff,lo,hi,p,p_holm,verdict,prob_improvement,poi_lo,poi_hi,seeds_needed,scenes,seeds\n",
    );
    let f = |x: Option<f64>| x.filter(|v| v.is_finite()).map(|v| v.to_string()).unwrap_or_default();
    for (name, cells) in &c.rows {
        for (cell, m) in cells.iter().zip(&METRICS) {
            let p = &cell.paired;
            let (poi, poi_i) =
                if m.key == "failure" { (Some(p.prob_improvement), p.prob_improvement_interval) } else { (None, None) };
            let seeds = match cell.seeds_needed {
                SeedsNeeded::Seeds(k) => k.to_string(),
                SeedsNeeded::MoreThan(k) => format!(">{k}"),
                SeedsNeeded::Unknown => String::new(),
            };
            out.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                crate::tables::csv_field(name),
                crate::tables::csv_field(&c.reference),
                m.key,
                f(Some(p.mean_diff)),
                f(p.interval.map(|i| i.lo)),
                f(p.interval.map(|i| i.hi)),
                f(Some(p.p_value)),
                f(Some(cell.p_holm)),
                cell.verdict.as_str(),
                f(poi),
                f(poi_i.map(|i| i.lo)),
                f(poi_i.map(|i| i.hi)),
                seeds,
                c.scenes,
                c.seeds
            ));
        }
    }
    out
}
