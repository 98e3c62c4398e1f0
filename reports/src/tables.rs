//! The paper's tables from an [`Aggregate`]: markdown, LaTeX (booktabs) and CSV.
//!
//! - Table II, closed-loop evaluation: μ_ADE, μ_D2R, D2R(≥4 m), μ_CL, CL(≥1), μ_ACC,
//!   ACC(≥2 m/s²), Failure;
//! - Table III, collisions by type: μ_CF, μ_CR, μ_CS, CF(≥1), CR(≥1), CS(≥1);
//! - Failures: scenes failed at least once (each counted once) next to each validator's count,
//!   so both ways of counting failures are visible (the paper's Failure sums D2R and the three
//!   collision types, so one scene can count up to four times).
//!
//! Cells are mean ± sample standard deviation (ddof 1) over seeds with two decimals; with one
//! seed the deviation is "–", and a metric with no scene to be taken over (every scene ended in
//! a planner error) is "–" alone. Lower is better in every column; the best mean of each column
//! is bold (ties at the shown precision all bold). `log-replay` replays the log, so it is the
//! reference row and is not ranked. Nor is a planner with planner errors: its row is marked (†)
//! and a note under the table says how many scenes failed and how many its metrics are over.

use crate::aggregate::{Aggregate, Stat};

/// The planner that replays the log: shown, never ranked.
pub const REFERENCE_PLANNER: &str = "log-replay";

/// One column: the metric key, its markdown header and its LaTeX header.
pub struct ColumnDef {
    /// Key into the aggregate.
    pub key: &'static str,
    /// Header in markdown and CSV.
    pub header: &'static str,
    /// Header in LaTeX.
    pub tex: &'static str,
}

/// One table.
pub struct TableDef {
    /// Short name (CSV `table` column, LaTeX label).
    pub name: &'static str,
    /// Title, the start of the caption.
    pub title: &'static str,
    /// Columns after the planner name.
    pub columns: &'static [ColumnDef],
}

const fn c(key: &'static str, header: &'static str, tex: &'static str) -> ColumnDef {
    ColumnDef { key, header, tex }
}

/// The tables of a report, in order.
pub const TABLES: [TableDef; 3] = [
    TableDef {
        name: "closed-loop",
        title: "Closed-loop evaluation",
        columns: &[
            c("ade_m", "μ_ADE (m)", r"$\mu_{\mathrm{ADE}}$ (m)"),
            c("d2r_mean_m", "μ_D2R (m)", r"$\mu_{\mathrm{D2R}}$ (m)"),
            c("d2r_fail", "D2R(≥4 m)", r"D2R($\geq$4\,m)"),
            c("cl_frames", "μ_CL", r"$\mu_{\mathrm{CL}}$"),
            c("cl_fail", "CL(≥1)", r"CL($\geq$1)"),
            c("acc_abs_mean_mps2", "μ_ACC (m/s²)", r"$\mu_{\mathrm{ACC}}$ (m/s$^2$)"),
            c("acc_over_2_pct", "ACC(≥2 m/s²) (%)", r"ACC($\geq$2\,m/s$^2$) (\%)"),
            c("failure", "Failure", "Failure"),
        ],
    },
    TableDef {
        name: "collisions",
        title: "Collisions by type (front, rear, side)",
        columns: &[
            c("cf_frames", "μ_CF", r"$\mu_{\mathrm{CF}}$"),
            c("cr_frames", "μ_CR", r"$\mu_{\mathrm{CR}}$"),
            c("cs_frames", "μ_CS", r"$\mu_{\mathrm{CS}}$"),
            c("cf_fail", "CF(≥1)", r"CF($\geq$1)"),
            c("cr_fail", "CR(≥1)", r"CR($\geq$1)"),
            c("cs_fail", "CS(≥1)", r"CS($\geq$1)"),
        ],
    },
    TableDef {
        name: "failures",
        title: "Failed scenes counted once, and per validator",
        columns: &[
            c("failed_scenes_unique", "failed scenes", "failed scenes"),
            c("failure", "Failure (sum)", "Failure (sum)"),
            c("d2r_fail", "D2R(≥4 m)", r"D2R($\geq$4\,m)"),
            c("cf_fail", "CF(≥1)", r"CF($\geq$1)"),
            c("cr_fail", "CR(≥1)", r"CR($\geq$1)"),
            c("cs_fail", "CS(≥1)", r"CS($\geq$1)"),
            c("cl_at_fault_fail", "CL_at_fault(≥1)", r"CL$_{\mathrm{at\,fault}}$($\geq$1)"),
            c("cl_at_fault_frames", "μ_CL_at_fault", r"$\mu_{\mathrm{CL,at\,fault}}$"),
            c("off_road_fail", "off-road", "off-road"),
            c("ttc_fail", "TTC(<0.95 s)", r"TTC($<$0.95\,s)"),
            c("passive_fail", "passive", "passive"),
            c("aggressive_fail", "aggressive", "aggressive"),
            c("uncomfortable", "uncomfortable", "uncomfortable"),
            c("planner_errors", "planner errors", "planner errors"),
        ],
    },
];

/// How the column meanings read under the tables.
const LEGEND: &str = "μ_ADE: mean displacement to the log; μ_D2R: mean distance to the logged path; D2R(≥4 m): \
scenes leaving the logged path by more than 4 m; μ_CL, μ_CF, μ_CR, μ_CS: colliding frames per scene (all, front, \
rear, side); CL(≥1) etc.: scenes with at least one collision of the type (CL sums the three); μ_ACC: mean \
|acceleration|; ACC(≥2 m/s²): share of frames at or above 2 m/s²; Failure: D2R(≥4 m) + CL(≥1); failed scenes: \
scenes with any failure or planner error, each counted once; passive / aggressive: l5kit's validators (±5 m/s \
against the log for more than 2.3 s); CL_at_fault(≥1), μ_CL_at_fault: scenes and colliding frames per scene where \
the ego was at fault by nuPlan's rule (it drove into a stopped agent, hit one with its front, or touched one \
sideways while not inside one lane; never while stopped or when hit from behind); off-road: scenes where a corner of the ego box \
left the drivable area (the map's lanes, drivable areas and road edges) by more than 0.3 m; TTC(<0.95 s): scenes with a \
time to collision at constant velocities below 0.95 s (nuPlan's bound); uncomfortable: scenes leaving nuPlan's \
comfort bounds, its signals filtered as nuPlan filters them.";

/// The note under a table with a deterministic planner (‡).
const DETERMINISTIC_NOTE: &str =
    "‡ deterministic: the same results at every seed (a planner that declares it is simulated at \
the first seed only), so one measurement, shown without a spread (its intervals are over the \
scenes of one seed).";

/// The mean and the deviation as shown; `None` where the metric is missing.
fn cell(s: Option<&Stat>) -> Option<(String, String)> {
    match s {
        Some(s) if !s.mean.is_finite() => None,
        None => Some(("–".into(), "–".into())),
        Some(s) => {
            let mean = format!("{:.2}", s.mean);
            let std = s.std.map(|v| format!("{v:.2}")).unwrap_or_else(|| "–".into());
            Some((mean, std))
        }
    }
}

/// Whether `planner` raised a planner error in some scene of some seed: such a row is marked and
/// never ranked, since the scenes it failed on are missing from its metrics.
pub fn has_errors(agg: &Aggregate, planner: &str) -> bool {
    agg.get(planner, "planner_errors").is_some_and(|s| s.mean > 0.0)
}

/// The note under a table for each planner with errors, in table order.
fn error_notes(agg: &Aggregate) -> Vec<String> {
    agg.planners
        .iter()
        .filter(|(p, _)| has_errors(agg, p))
        .map(|(p, _)| {
            let mean = |k: &str| agg.get(p, k).map(|s| s.mean).unwrap_or(f64::NAN);
            format!(
                "† {p}: a planner error in {:.2} of {:.2} scenes per seed (mean over seeds); each counts as a failed \
                 scene (in Failure and failed scenes), its other metrics are over the {:.2} scenes that ran to their \
                 end, and the planner is not ranked.",
                mean("planner_errors"),
                mean("scenes"),
                mean("scenes_scored")
            )
        })
        .collect()
}

/// Whether each (planner, column) cell is the best of its column.
fn best_cells(agg: &Aggregate, table: &TableDef) -> Vec<Vec<bool>> {
    let shown = |p: &str, k: &str| agg.get(p, k).map(|s| format!("{:.2}", s.mean));
    let mut best = vec![vec![false; table.columns.len()]; agg.planners.len()];
    for (j, col) in table.columns.iter().enumerate() {
        let ranked: Vec<(usize, f64)> = agg
            .planners
            .iter()
            .enumerate()
            .filter(|(_, (p, _))| p != REFERENCE_PLANNER && !has_errors(agg, p))
            .filter_map(|(i, (p, _))| agg.get(p, col.key).map(|s| (i, s.mean)))
            .filter(|(_, m)| m.is_finite())
            .collect();
        let Some(min) = ranked.iter().map(|(_, m)| *m).reduce(f64::min) else { continue };
        let min_shown = format!("{min:.2}");
        for (i, _) in ranked {
            if shown(&agg.planners[i].0, col.key).as_deref() == Some(min_shown.as_str()) {
                best[i][j] = true;
            }
        }
    }
    best
}

fn caption(agg: &Aggregate, table: &TableDef) -> String {
    let seeds = agg.seeds.len();
    format!(
        "{} on {} ({} scenes): mean ± sample standard deviation (ddof 1) over {} seed{}{}. Lower is better; \
         the best mean per column is bold ({} is the reference and not ranked).",
        table.title,
        agg.set,
        agg.scenes,
        seeds,
        if seeds == 1 { "" } else { "s" },
        if seeds == 1 { " (one seed: no deviation, shown as –)" } else { "" },
        REFERENCE_PLANNER
    )
}

/// The tables as markdown.
pub fn markdown(agg: &Aggregate) -> String {
    let mut out = String::new();
    for table in &TABLES {
        let best = best_cells(agg, table);
        out.push_str(&format!("**{}**\n\n", caption(agg, table)));
        out.push_str("| Planner |");
        for c in table.columns {
            out.push_str(&format!(" {} |", c.header));
        }
        out.push_str("\n|:--|");
        for _ in table.columns {
            out.push_str("--:|");
        }
        out.push('\n');
        for (i, (planner, _)) in agg.planners.iter().enumerate() {
            let mark = if has_errors(agg, planner) { " †" } else { "" };
            let once = agg.deterministic.contains(planner);
            out.push_str(&format!("| {}{mark}{} |", planner.replace('|', "\\|"), if once { " ‡" } else { "" }));
            for (j, c) in table.columns.iter().enumerate() {
                let text = match cell(agg.get(planner, c.key)) {
                    Some((mean, _)) if once => mean,
                    Some((mean, std)) => format!("{mean} ± {std}"),
                    None => "–".into(),
                };
                if best[i][j] {
                    out.push_str(&format!(" **{text}** |"));
                } else {
                    out.push_str(&format!(" {text} |"));
                }
            }
            out.push('\n');
        }
        out.push('\n');
        for note in error_notes(agg) {
            out.push_str(&note);
            out.push_str("\n\n");
        }
        if !agg.deterministic.is_empty() {
            out.push_str(DETERMINISTIC_NOTE);
            out.push_str("\n\n");
        }
    }
    out.push_str(&interval_markdown(agg));
    out.push_str(LEGEND);
    out.push('\n');
    out
}

/// The closed-loop table's columns again with their 95 % hierarchical bootstrap intervals
/// (seeds, then scenes within each), then the interquartile means of the per-scene metrics
/// with theirs; empty where the aggregate carries no intervals.
fn interval_markdown(agg: &Aggregate) -> String {
    if !has_intervals(agg) {
        return String::new();
    }
    let table = &TABLES[0];
    let mut out = format!(
        "**{} on {}: mean [95 % hierarchical bootstrap interval: {} resamples of the seeds, then of the scenes \
         within each].**\n\n| Planner |",
        table.title,
        agg.set,
        stats::RESAMPLES
    );
    for c in table.columns {
        out.push_str(&format!(" {} |", c.header));
    }
    out.push_str("\n|:--|");
    out.push_str(&"--:|".repeat(table.columns.len()));
    out.push('\n');
    for (planner, _) in &agg.planners {
        out.push_str(&format!("| {} |", planner.replace('|', "\\|")));
        for c in table.columns {
            out.push_str(&format!(
                " {} |",
                with_interval(agg.get(planner, c.key).map(|s| (s.mean, s.intervals.boot95)))
            ));
        }
        out.push('\n');
    }
    out.push_str(
        "\n**Interquartile means (IQM) over all (seed, scene) values of the per-scene metrics: the mean of the middle \
         half, robust to the few scenes where a planner goes wild [95 % hierarchical bootstrap interval].**\n\n| Planner |",
    );
    for key in harness::summary::IQM_KEYS {
        out.push_str(&format!(" IQM {} |", header_of(key)));
    }
    out.push_str("\n|:--|");
    out.push_str(&"--:|".repeat(harness::summary::IQM_KEYS.len()));
    out.push('\n');
    for (planner, _) in &agg.planners {
        out.push_str(&format!("| {} |", planner.replace('|', "\\|")));
        for key in harness::summary::IQM_KEYS {
            let cell = agg.get(planner, key).and_then(|s| s.intervals.iqm.map(|m| (m, s.intervals.iqm95)));
            out.push_str(&format!(" {} |", with_interval(cell)));
        }
        out.push('\n');
    }
    out.push('\n');
    out
}

/// Whether the aggregate carries the intervals of `summary.json` ([`Aggregate::attach_intervals`]).
fn has_intervals(agg: &Aggregate) -> bool {
    agg.planners.iter().any(|(_, m)| m.values().any(|s| s.intervals.boot95.is_some()))
}

/// The header of `key` in the tables (its key where no table shows it).
fn header_of(key: &str) -> &str {
    TABLES.iter().flat_map(|t| t.columns.iter()).find(|c| c.key == key).map_or(key, |c| c.header)
}

/// "m [lo, hi]" with two decimals; "–" for a missing value.
fn with_interval(v: Option<(f64, Option<stats::Interval>)>) -> String {
    match v {
        Some((m, i)) if m.is_finite() => match i {
            Some(i) => format!("{m:.2} [{:.2}, {:.2}]", i.lo, i.hi),
            None => format!("{m:.2}"),
        },
        _ => "–".into(),
    }
}

/// Escapes text for LaTeX.
fn tex_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '\\' => out.push_str(r"\textbackslash{}"),
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(ch);
            }
            '~' => out.push_str(r"\textasciitilde{}"),
            '^' => out.push_str(r"\textasciicircum{}"),
            '±' => out.push_str(r"$\pm$"),
            '–' => out.push_str("--"),
            _ => out.push(ch),
        }
    }
    out
}

/// The tables as LaTeX `table` environments (booktabs), for `\input` into a paper.
pub fn latex(agg: &Aggregate) -> String {
    let mut out = String::from("% Written by `bench report`. Needs \\usepackage{booktabs}.\n");
    for table in &TABLES {
        let best = best_cells(agg, table);
        out.push_str("\\begin{table}[t]\n\\centering\n\\small\n");
        out.push_str(&format!("\\caption{{{}}}\n", tex_escape(&caption(agg, table))));
        out.push_str(&format!("\\label{{tab:bench-{}}}\n", table.name));
        out.push_str(&format!("\\begin{{tabular}}{{l{}}}\n\\toprule\n", "r".repeat(table.columns.len())));
        out.push_str("Planner");
        for c in table.columns {
            out.push_str(&format!(" & {}", c.tex));
        }
        out.push_str(" \\\\\n\\midrule\n");
        for (i, (planner, _)) in agg.planners.iter().enumerate() {
            out.push_str(&tex_escape(planner));
            if has_errors(agg, planner) {
                out.push_str(r"$^\dagger$");
            }
            let once = agg.deterministic.contains(planner);
            if once {
                out.push_str(r"$^\ddagger$");
            }
            for (j, c) in table.columns.iter().enumerate() {
                let Some((mean, std)) = cell(agg.get(planner, c.key)) else {
                    out.push_str(" & --");
                    continue;
                };
                if once {
                    if best[i][j] {
                        out.push_str(&format!(" & \\textbf{{{mean}}}"));
                    } else {
                        out.push_str(&format!(" & {mean}"));
                    }
                    continue;
                }
                let std = if std == "–" { "--".to_string() } else { std };
                if best[i][j] {
                    out.push_str(&format!(" & \\textbf{{{mean}}} $\\pm$ \\textbf{{{std}}}"));
                } else {
                    out.push_str(&format!(" & {mean} $\\pm$ {std}"));
                }
            }
            out.push_str(" \\\\\n");
        }
        out.push_str("\\bottomrule\n\\end{tabular}\n");
        for note in error_notes(agg) {
            out.push_str(&format!(
                "\n\\smallskip\\footnotesize {}\n",
                tex_escape(&note).replacen('†', r"$^\dagger$", 1)
            ));
        }
        if !agg.deterministic.is_empty() {
            out.push_str(&format!(
                "\n\\smallskip\\footnotesize {}\n",
                tex_escape(DETERMINISTIC_NOTE).replacen('‡', r"$^\ddagger$", 1)
            ));
        }
        out.push_str("\\end{table}\n\n");
    }
    if has_intervals(agg) {
        let table = &TABLES[0];
        out.push_str("\\begin{table}[t]\n\\centering\n\\small\n");
        out.push_str(&format!(
            "\\caption{{{}}}\n\\label{{tab:bench-intervals}}\n",
            tex_escape(&format!(
                "{} on {}: mean and 95 % hierarchical bootstrap interval (seeds, then scenes within each).",
                table.title, agg.set
            ))
        ));
        out.push_str(&format!("\\begin{{tabular}}{{l{}}}\n\\toprule\nPlanner", "r".repeat(table.columns.len())));
        for c in table.columns {
            out.push_str(&format!(" & {}", c.tex));
        }
        out.push_str(" \\\\\n\\midrule\n");
        for (planner, _) in &agg.planners {
            out.push_str(&tex_escape(planner));
            for c in table.columns {
                let text = with_interval(agg.get(planner, c.key).map(|s| (s.mean, s.intervals.boot95)));
                out.push_str(&format!(" & {}", tex_escape(&text)));
            }
            out.push_str(" \\\\\n");
        }
        out.push_str("\\bottomrule\n\\end{tabular}\n\\end{table}\n\n");
    }
    out
}

/// A document that compiles the tables on their own: `pdflatex tables-standalone.tex`.
pub const LATEX_WRAPPER: &str = "\\documentclass{article}\n\\usepackage[T1]{fontenc}\n\\usepackage{booktabs}\n\
\\begin{document}\n\\input{tables.tex}\n\\end{document}\n";

/// A CSV field, quoted where it must be.
pub(crate) fn csv_field(s: &str) -> String {
    if s.contains(',') || s.contains('"') || s.contains('\n') {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The tables as CSV, one row per (table, planner, column):
/// `table,planner,metric,header,mean,std,seeds,t95_lo,t95_hi,boot95_lo,boot95_hi,iqm,iqm95_lo,iqm95_hi`,
/// numbers at full precision; `std` and the t interval are empty with one seed, the IQM columns
/// where the metric has none.
pub fn csv(agg: &Aggregate) -> String {
    let mut out = String::from(
        "table,planner,metric,header,mean,std,seeds,t95_lo,t95_hi,boot95_lo,boot95_hi,iqm,iqm95_lo,iqm95_hi\n",
    );
    for table in &TABLES {
        for (planner, _) in &agg.planners {
            for c in table.columns {
                let (mean, std) = match agg.get(planner, c.key) {
                    Some(s) if s.mean.is_finite() => {
                        (format!("{}", s.mean), s.std.map(|v| format!("{v}")).unwrap_or_default())
                    }
                    _ => (String::new(), String::new()),
                };
                let iv = agg.get(planner, c.key).map(|s| s.intervals.clone()).unwrap_or_default();
                let ends = |i: Option<stats::Interval>| {
                    i.map(|i| format!("{},{}", i.lo, i.hi)).unwrap_or_else(|| ",".to_string())
                };
                out.push_str(&format!(
                    "{},{},{},{},{},{},{},{},{},{},{}\n",
                    table.name,
                    csv_field(planner),
                    c.key,
                    csv_field(c.header),
                    mean,
                    std,
                    agg.seeds.len(),
                    ends(iv.t95),
                    ends(iv.boot95),
                    iv.iqm.map(|m| m.to_string()).unwrap_or_default(),
                    ends(iv.iqm95)
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn agg(seeds: usize) -> Aggregate {
        let stat = |mean: f64| Stat { mean, std: (seeds > 1).then_some(0.5), ..Default::default() };
        let metrics = |base: f64| -> BTreeMap<String, Stat> {
            let mut m: BTreeMap<String, Stat> =
                crate::aggregate::METRICS.iter().map(|k| (k.to_string(), stat(base))).collect();
            m.insert("planner_errors".into(), Stat { mean: 0.0, std: None, ..Default::default() });
            m
        };
        Aggregate {
            set: "heldout".into(),
            scenes: 3,
            seeds: (0..seeds as u64).collect(),
            deterministic: vec![],
            planners: vec![
                ("log-replay".into(), metrics(0.0)),
                ("a_b".into(), metrics(2.0)),
                ("c".into(), metrics(1.004)),
                ("d".into(), metrics(0.996)),
            ],
        }
    }

    #[test]
    fn best_cells_skip_the_reference_and_tie_at_the_shown_precision() {
        let md = markdown(&agg(3));
        assert!(md.contains("| log-replay | 0.00 ± 0.50 |"), "the reference is never bold");
        assert!(md.contains("| c | **1.00 ± 0.50** |") && md.contains("| d | **1.00 ± 0.50** |"));
        assert!(md.contains("| a_b | 2.00 ± 0.50 |"));
        let tex = latex(&agg(3));
        assert!(tex.contains(r"a\_b & 2.00 $\pm$ 0.50"));
        assert!(tex.contains(r"c & \textbf{1.00} $\pm$ \textbf{0.50}"));
        assert_eq!(tex.matches(r"\begin{table}").count(), 3);
        assert_eq!(tex.matches(r"\end{table}").count(), 3);
    }

    #[test]
    fn one_seed_shows_a_dash_not_nan() {
        let a = agg(1);
        for text in [markdown(&a), latex(&a), csv(&a)] {
            assert!(!text.contains("NaN") && !text.contains("nan"), "{text}");
        }
        assert!(markdown(&a).contains("2.00 ± –"));
        assert!(latex(&a).contains(r"2.00 $\pm$ --"));
        assert!(csv(&a).contains("closed-loop,a_b,ade_m,μ_ADE (m),2,,1,,,,,,,\n"));
    }
}
