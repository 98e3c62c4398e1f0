//! Aggregation of a run directory with polars: the unit files (one per planner and seed) are read
//! into one frame, reduced per (planner, seed) with the definitions of `harness::summary::KEYS`,
//! then to mean and sample standard deviation (ddof 1) over seeds per planner.
//!
//! `harness::summary` computes the same numbers in plain Rust for `summary.json`; the tests hold
//! the two to agreement, so a definition cannot drift in one place only.

use std::collections::BTreeMap;
use std::path::Path;

use polars::prelude::*;

use crate::ReportError;

/// Per-seed metrics the report shows: the `summary.json` keys plus the validator counts of the
/// failures table.
pub const METRICS: [&str; 25] = [
    "ade_m",
    "d2r_mean_m",
    "d2r_fail",
    "cl_frames",
    "cf_frames",
    "cr_frames",
    "cs_frames",
    "cf_fail",
    "cr_fail",
    "cs_fail",
    "cl_fail",
    "cl_at_fault_frames",
    "cl_at_fault_fail",
    "off_road_fail",
    "ttc_fail",
    "acc_abs_mean_mps2",
    "acc_over_2_pct",
    "failure",
    "failed_scenes_unique",
    "planner_errors",
    "passive_fail",
    "aggressive_fail",
    "uncomfortable",
    "scenes",
    "scenes_scored",
];

/// One metric of one planner over seeds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stat {
    /// Mean over seeds.
    pub mean: f64,
    /// Sample standard deviation (ddof 1); `None` with one seed.
    pub std: Option<f64>,
    /// Intervals and the interquartile mean, from `summary.json` ([`Aggregate::attach_intervals`]).
    pub intervals: Intervals,
}

/// A metric's 95 % intervals (`harness::summary`): over seeds (Student t), over seeds and
/// scenes (hierarchical bootstrap), and the interquartile mean of its per-scene values with its
/// bootstrap interval, where `summary.json` has them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Intervals {
    /// Student t interval of the mean over seeds.
    pub t95: Option<stats::Interval>,
    /// Hierarchical bootstrap interval.
    pub boot95: Option<stats::Interval>,
    /// Interquartile mean over the (seed, scene) values.
    pub iqm: Option<f64>,
    /// Its bootstrap interval.
    pub iqm95: Option<stats::Interval>,
}

/// What a report is made of.
#[derive(Clone, Debug, PartialEq)]
pub struct Aggregate {
    /// The scene set's name (from the manifest).
    pub set: String,
    /// Scenes in the set.
    pub scenes: usize,
    /// Seeds of the run.
    pub seeds: Vec<u64>,
    /// Planners in table (registry) order, each with its metrics keyed as [`METRICS`].
    pub planners: Vec<(String, BTreeMap<String, Stat>)>,
    /// Planners whose seeds gave identical results (from `summary.json`): shown once, without a
    /// spread.
    pub deterministic: Vec<String>,
}

impl Aggregate {
    /// The metric `key` of `planner`.
    pub fn get(&self, planner: &str, key: &str) -> Option<&Stat> {
        self.planners.iter().find(|(p, _)| p == planner).and_then(|(_, m)| m.get(key))
    }

    /// Copies the intervals of `summary` (a `summary.json` of the same run) into the metrics
    /// that have them.
    pub fn attach_intervals(&mut self, summary: &harness::manifest::RunSummary) {
        self.deterministic = summary.deterministic_planners.clone();
        let interval = |v: Option<[f64; 2]>| v.map(|[lo, hi]| stats::Interval { lo, hi });
        for (planner, metrics) in &mut self.planners {
            for (key, stat) in metrics.iter_mut() {
                stat.intervals = match summary.metric(planner, key) {
                    Some(e) => Intervals {
                        t95: interval(e.t95),
                        boot95: interval(e.boot95),
                        iqm: e.iqm,
                        iqm95: interval(e.iqm95),
                    },
                    None => Intervals::default(),
                };
            }
        }
    }
}

fn polars_err(path: &Path) -> impl Fn(PolarsError) -> ReportError + '_ {
    move |e| ReportError::Invalid { path: path.to_path_buf(), what: e.to_string() }
}

/// The per-scene frame of every unit, with `planner` and `seed` columns.
fn units_frame(
    dir: &Path,
    manifest: &harness::manifest::RunManifest,
    planners: &[String],
    seeds: &[u64],
) -> Result<LazyFrame, ReportError> {
    let sums = harness::experiment::Checksums::of(manifest);
    let mut frames = Vec::new();
    for name in planners {
        for &seed in seeds {
            // A seed skipped for a deterministic planner has the results of the seed it ran.
            let (path, _) = harness::experiment::results_files(dir, manifest, name, seed);
            sums.verify(dir, &path).map_err(|e| ReportError::Run(e.to_string()))?;
            let df = harness::results::read_parquet(&path).map_err(|e| ReportError::Run(e.to_string()))?;
            frames.push(df.lazy().with_columns([lit(name.as_str()).alias("planner"), lit(seed).alias("seed")]));
        }
    }
    if frames.is_empty() {
        return Err(ReportError::Invalid { path: dir.join("manifest.json"), what: "the run has no unit".into() });
    }
    concat(frames, UnionArgs::default()).map_err(polars_err(dir))
}

fn f(name: &str) -> Expr {
    col(name).cast(DataType::Float64)
}

/// The per-(planner, seed) expressions, named as [`METRICS`]. A scene with a planner error
/// counts once in `failure`, `failed_scenes_unique` and `planner_errors` and nowhere else; the
/// other metrics are over the `scenes_scored` scenes without one, and null when there is none.
fn seed_exprs() -> Vec<Expr> {
    let scored = col("error").is_null();
    let errored = col("error").is_not_null();
    let cf = col("cf_frames").gt(lit(0)).and(scored.clone());
    let cr = col("cr_frames").gt(lit(0)).and(scored.clone());
    let cs = col("cs_frames").gt(lit(0)).and(scored.clone());
    let d2r = col("d2r_fail").and(scored.clone());
    let count = |e: Expr| e.cast(DataType::Float64).sum();
    let mean = |e: Expr| e.filter(scored.clone()).mean();
    let sum = |e: Expr| e.filter(scored.clone()).sum();
    let n_scored = count(scored.clone());
    let acc_frames = sum(f("acc_frames"));
    // Missing without a scored scene; 0 when the scored scenes are too short for an acceleration.
    let per_acc_frame = |total: Expr| {
        when(n_scored.clone().eq(lit(0.0)))
            .then(lit(NULL).cast(DataType::Float64))
            .when(acc_frames.clone().gt(lit(0.0)))
            .then(total / acc_frames.clone())
            .otherwise(lit(0.0))
    };
    let any_failure = errored.clone().or(d2r.clone()).or(cf.clone()).or(cr.clone()).or(cs.clone());
    vec![
        mean(f("ade_m")).alias("ade_m"),
        mean(f("d2r_mean_m")).alias("d2r_mean_m"),
        count(d2r.clone()).alias("d2r_fail"),
        mean(f("cf_frames") + f("cr_frames") + f("cs_frames")).alias("cl_frames"),
        mean(f("cf_frames")).alias("cf_frames"),
        mean(f("cr_frames")).alias("cr_frames"),
        mean(f("cs_frames")).alias("cs_frames"),
        count(cf.clone()).alias("cf_fail"),
        count(cr.clone()).alias("cr_fail"),
        count(cs.clone()).alias("cs_fail"),
        (count(cf.clone()) + count(cr.clone()) + count(cs.clone())).alias("cl_fail"),
        mean(f("at_fault_frames")).alias("cl_at_fault_frames"),
        count(col("at_fault_frames").gt(lit(0)).and(scored.clone())).alias("cl_at_fault_fail"),
        count(col("off_road_frames").gt(lit(0)).and(scored.clone())).alias("off_road_fail"),
        count(col("ttc_frames").gt(lit(0)).and(scored.clone())).alias("ttc_fail"),
        per_acc_frame(sum(f("acc_abs_mean_mps2") * f("acc_frames"))).alias("acc_abs_mean_mps2"),
        per_acc_frame(lit(100.0) * sum(f("acc_over_2_frames"))).alias("acc_over_2_pct"),
        (count(d2r) + count(cf) + count(cr) + count(cs) + count(errored.clone())).alias("failure"),
        count(any_failure).alias("failed_scenes_unique"),
        count(errored).alias("planner_errors"),
        count(col("passive").and(scored.clone())).alias("passive_fail"),
        count(col("aggressive").and(scored.clone())).alias("aggressive_fail"),
        count(col("comfortable").not().and(scored)).alias("uncomfortable"),
        f("ade_m").count().cast(DataType::Float64).alias("scenes"),
        n_scored.alias("scenes_scored"),
    ]
}

/// Reads the manifest and the unit files of the finished run in `dir` and aggregates them.
pub fn aggregate(dir: &Path) -> Result<Aggregate, ReportError> {
    let manifest = harness::experiment::read_manifest(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    let (planners, seeds) = (manifest.planners.clone(), manifest.seeds.clone());
    // Stable groups, in the order the unit files are read (planner, then seed): the sums over
    // seeds then always run in one order, so the same run gives the same bytes (an unstable
    // group_by gave the last digit of a std a different value from one report to the next).
    let per_seed = units_frame(dir, &manifest, &planners, &seeds)?
        .group_by_stable([col("planner"), col("seed")])
        .agg(seed_exprs());
    let mut over: Vec<Expr> = Vec::new();
    for k in METRICS {
        over.push(col(k).mean().alias(format!("{k}:mean")));
        over.push(col(k).std(1).alias(format!("{k}:std")));
    }
    let df = per_seed.group_by_stable([col("planner")]).agg(over).collect().map_err(polars_err(dir))?;
    let names = df.column("planner").map_err(polars_err(dir))?.str().map_err(polars_err(dir))?.clone();
    let mut by_planner: BTreeMap<String, BTreeMap<String, Stat>> = BTreeMap::new();
    for i in 0..df.height() {
        let name = names.get(i).unwrap_or_default().to_string();
        let mut m = BTreeMap::new();
        for k in METRICS {
            let get = |c: &str| -> Result<Option<f64>, ReportError> {
                Ok(df.column(c).map_err(polars_err(dir))?.f64().map_err(polars_err(dir))?.get(i))
            };
            let mean = get(&format!("{k}:mean"))?.unwrap_or(f64::NAN);
            // A single seed gives a null (ddof 1 over one value); keep it as "no std".
            let std = get(&format!("{k}:std"))?.filter(|s| s.is_finite() && seeds.len() > 1);
            m.insert(k.to_string(), Stat { mean, std, intervals: Intervals::default() });
        }
        by_planner.insert(name, m);
    }
    let ordered = planners
        .iter()
        .map(|p| {
            by_planner.remove(p).map(|m| (p.clone(), m)).ok_or_else(|| ReportError::Invalid {
                path: dir.to_path_buf(),
                what: format!("no rows for planner {p}"),
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(Aggregate {
        set: manifest.scenes.set.clone(),
        scenes: manifest.scenes.count,
        seeds,
        planners: ordered,
        deterministic: Vec::new(),
    })
}
