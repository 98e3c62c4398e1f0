//! Plots of a run, each as SVG and PNG (plotters), in `DIR/plots/`:
//! - `failures`: per planner, the paper's Failure (sum over validators), scenes failed at least
//!   once, D2R(≥4 m) and CL(≥1), mean over seeds with 95 % interval error bars (t over seeds, else
//!   the bootstrap over scenes);
//! - `actions`: the marginal distributions of acceleration and yaw rate of each planner over every
//!   simulated frame of every seed, against the logs' (the `log-replay` rows), like the SoftCTRL
//!   paper's Fig. 3;
//! - `worst-speed`: speed and acceleration over time of the three worst units (see
//!   [`crate::replay`]), each against its logged speed where the run has log replay;
//! - `training`: the validation loss of the imitation checkpoints the run used, against steps;
//! - `rl-training`: the RL checkpoints' closed-loop validation (failures, colliding frames, mean
//!   return) against environment steps, like the SoftCTRL paper's Fig. 4–5;
//! - `compare`: the paired differences in failures against the reference (a forest plot);
//! - `profiles`: each planner's performance profiles ([`crate::profiles`]) with their bootstrap
//!   bands.
//!
//! Text needs a TrueType font: the first of [`FONT_DIRS`] that holds a `.ttf` (DejaVu Sans
//! preferred) is used. Where none is installed the plots are skipped with that reason.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use polars::prelude::*;

use crate::aggregate::Aggregate;
use crate::replay::WorstUnit;
use crate::ReportError;

/// Where a TrueType font is looked for.
pub const FONT_DIRS: [&str; 3] = ["/usr/share/fonts", "/usr/local/share/fonts", "/Library/Fonts"];

const FONT: &str = "sans-serif";
const SIZE: (u32, u32) = (1000, 520);
const PALETTE: [RGBColor; 10] = [
    RGBColor(33, 33, 33),
    RGBColor(230, 81, 0),
    RGBColor(30, 136, 229),
    RGBColor(67, 160, 71),
    RGBColor(142, 36, 170),
    RGBColor(0, 172, 193),
    RGBColor(216, 27, 96),
    RGBColor(121, 85, 72),
    RGBColor(251, 160, 0),
    RGBColor(96, 125, 139),
];

fn find_ttf(dir: &Path, depth: usize) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else { return out };
    let mut entries: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() && depth > 0 {
            out.extend(find_ttf(&p, depth - 1));
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("ttf")) {
            out.push(p);
        }
    }
    out
}

/// No TrueType font for plot text was found: plots are skipped (the tables do not need one).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("no TrueType font under {} (install e.g. fonts-dejavu-core)", FONT_DIRS.join(", "))]
pub struct NoFont;

/// Registers a system font for plot text once; `Err` where there is none.
pub fn ensure_font() -> Result<(), NoFont> {
    static FONT_STATE: std::sync::OnceLock<Result<(), NoFont>> = std::sync::OnceLock::new();
    FONT_STATE
        .get_or_init(|| {
            let mut fonts: Vec<PathBuf> = FONT_DIRS.iter().flat_map(|d| find_ttf(Path::new(d), 4)).collect();
            fonts.sort_by_key(|p| {
                let name = p.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
                (!name.starts_with("dejavusans."), !name.contains("sans"), name.contains("bold"), name)
            });
            for path in fonts {
                let Ok(bytes) = std::fs::read(&path) else { continue };
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_ok() {
                    tracing::debug!("plot font: {}", path.display());
                    return Ok(());
                }
            }
            Err(NoFont)
        })
        .clone()
}

type Drawer<'a> = dyn Fn(&DrawingArea<SVGBackend, Shift>) -> Result<(), String> + 'a;
type PngDrawer<'a> = dyn Fn(&DrawingArea<BitMapBackend, Shift>) -> Result<(), String> + 'a;

/// Draws one figure as `{stem}.svg` and `{stem}.png`.
fn both(dir: &Path, stem: &str, svg: &Drawer<'_>, png: &PngDrawer<'_>) -> Result<Vec<PathBuf>, ReportError> {
    both_sized(dir, stem, SIZE, svg, png)
}

/// [`both`] at `size` pixels.
fn both_sized(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    svg: &Drawer<'_>,
    png: &PngDrawer<'_>,
) -> Result<Vec<PathBuf>, ReportError> {
    let fail = |path: &Path, what: String| ReportError::Invalid { path: path.to_path_buf(), what };
    let svg_path = dir.join(format!("{stem}.svg"));
    {
        let root = SVGBackend::new(&svg_path, size).into_drawing_area();
        svg(&root).map_err(|e| fail(&svg_path, e))?;
        root.present().map_err(|e| fail(&svg_path, e.to_string()))?;
    }
    let png_path = dir.join(format!("{stem}.png"));
    {
        let root = BitMapBackend::new(&png_path, size).into_drawing_area();
        png(&root).map_err(|e| fail(&png_path, e))?;
        root.present().map_err(|e| fail(&png_path, e.to_string()))?;
    }
    Ok(vec![svg_path, png_path])
}

fn e2s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// The series legend of a chart, in plotters' default place, on a translucent white box.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    font_size: u32,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, font_size))
        .draw()
        .map_err(e2s)
}

/// The failures figure.
fn draw_failures<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, agg: &Aggregate) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(e2s)?;
    let metrics = [
        ("failure", "Failure (sum)"),
        ("failed_scenes_unique", "failed scenes"),
        ("d2r_fail", "D2R(≥4 m)"),
        ("cl_fail", "CL(≥1)"),
    ];
    let n = agg.planners.len();
    let top = agg
        .planners
        .iter()
        .flat_map(|(p, _)| metrics.iter().filter_map(|(k, _)| agg.get(p, k)).map(|s| error_bar(s).1.max(s.mean)))
        .fold(1.0f64, f64::max)
        * 1.15;
    let names: Vec<String> = agg.planners.iter().map(|(p, _)| p.clone()).collect();
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!(
                "Failures on {} ({} scenes), mean over {} seed(s), 95 % intervals",
                agg.set,
                agg.scenes,
                agg.seeds.len()
            ),
            (FONT, 22),
        )
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..n as f64, 0f64..top)
        .map_err(e2s)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n.max(1) * 2 + 1)
        .x_label_formatter(&|x| band(*x).and_then(|i| names.get(i).cloned()).unwrap_or_default())
        .y_desc("scenes")
        .label_style((FONT, 15))
        .draw()
        .map_err(e2s)?;
    let width = 0.8 / metrics.len() as f64;
    for (j, (key, label)) in metrics.iter().enumerate() {
        let colour = PALETTE[(j + 1) % PALETTE.len()];
        let bars: Vec<(f64, f64, f64, f64)> = (0..n)
            .filter_map(|i| {
                agg.get(&names[i], key).map(|s| {
                    let (lo, hi) = error_bar(s);
                    (i as f64 + 0.1 + j as f64 * width, s.mean, lo, hi)
                })
            })
            .collect();
        chart
            .draw_series(
                bars.iter().map(|(x, m, _, _)| Rectangle::new([(*x, 0.0), (*x + width * 0.9, *m)], colour.filled())),
            )
            .map_err(e2s)?
            .label(*label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], colour.filled()));
        chart
            .draw_series(bars.iter().filter(|b| b.3 > b.2).map(|(x, _, lo, hi)| {
                let c = x + width * 0.45;
                PathElement::new(vec![(c, *lo), (c, *hi)], BLACK.stroke_width(2))
            }))
            .map_err(e2s)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(e2s)?;
    Ok(())
}

/// The band (one per planner, a unit wide) whose centre an axis label at `v` marks, if it marks
/// one: labels fall at every half unit, and only the centres are named.
fn band(v: f64) -> Option<usize> {
    let i = v.floor() as usize;
    ((v - i as f64 - 0.5).abs() < 0.26).then_some(i)
}

/// The error bar of a failures bar: the t interval over seeds where there is one, else the
/// bootstrap interval (one seed, or a deterministic planner: over its scenes), else the mean.
fn error_bar(s: &crate::aggregate::Stat) -> (f64, f64) {
    match s.intervals.t95.or(s.intervals.boot95) {
        Some(i) => (i.lo, i.hi),
        None => (s.mean, s.mean),
    }
}

/// Values of the columns `names` of every frames file of `planner` (all seeds), one list per
/// column, each file read once (a seed skipped for a deterministic planner is the seed it ran).
fn frame_columns(dir: &Path, planner: &str, seeds: &[u64], names: &[&str]) -> Result<Vec<Vec<f64>>, ReportError> {
    let manifest = harness::experiment::read_manifest(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    let sums = harness::experiment::Checksums::of(&manifest);
    let mut out = vec![Vec::new(); names.len()];
    for &seed in seeds {
        let (_, path) = harness::experiment::results_files(dir, &manifest, planner, seed);
        sums.verify(dir, &path).map_err(|e| ReportError::Run(e.to_string()))?;
        let bad = |e: PolarsError| ReportError::Invalid { path: path.clone(), what: e.to_string() };
        let df =
            harness::results::read_parquet_columns(&path, Some(names)).map_err(|e| ReportError::Run(e.to_string()))?;
        for (column, values) in names.iter().zip(out.iter_mut()) {
            let ca = df.column(column).map_err(bad)?.f64().map_err(bad)?.clone();
            values.extend((0..ca.len()).filter_map(|i| ca.get(i)).filter(|v| v.is_finite()));
        }
    }
    Ok(out)
}

/// A density histogram of `xs` over `lo..hi` in `bins` bins, as (bin centre, density).
fn density(xs: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<(f64, f64)> {
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for x in xs {
        if *x >= lo && *x < hi {
            // (x − lo)/w can round up to `bins` for x just below `hi`.
            counts[(((x - lo) / w) as usize).min(bins - 1)] += 1;
        }
    }
    let total = xs.len().max(1) as f64;
    counts.iter().enumerate().map(|(i, c)| (lo + (i as f64 + 0.5) * w, *c as f64 / (total * w))).collect()
}

/// The action-distribution figure: `series` holds (planner, accel values, yaw-rate values).
fn draw_actions<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    series: &[(String, Vec<f64>, Vec<f64>)],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(e2s)?;
    let panels = root.split_evenly((1, 2));
    for (k, (area, (title, unit, lo, hi))) in
        panels.iter().zip([("acceleration", "m/s²", -6.0, 6.0), ("yaw rate", "rad/s", -0.8, 0.8)]).enumerate()
    {
        let curves: Vec<(String, Vec<(f64, f64)>)> = series
            .iter()
            .map(|(p, acc, yaw)| {
                let xs = if k == 0 { acc } else { yaw };
                let name = if p == crate::tables::REFERENCE_PLANNER { "log".to_string() } else { p.clone() };
                (name, density(xs, lo, hi, 60))
            })
            .collect();
        let top = curves.iter().flat_map(|(_, c)| c.iter().map(|p| p.1)).fold(0.1f64, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{title}, all simulated frames"), (FONT, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(lo..hi, 0f64..top)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .x_desc(format!("{title} ({unit})"))
            .y_desc("density")
            .label_style((FONT, 14))
            .draw()
            .map_err(e2s)?;
        for (i, (name, pts)) in curves.into_iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            let style = if name == "log" { colour.stroke_width(3) } else { colour.stroke_width(2) };
            chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(e2s)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(3)));
        }
        draw_legend(&mut chart, 14)?;
    }
    Ok(())
}

/// Time series of one worst unit: (label, dt, speed, accel, logged speed if known).
type WorstSeries = (String, f64, Vec<f64>, Vec<f64>, Option<Vec<f64>>);

fn draw_worst<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, series: &[WorstSeries]) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(e2s)?;
    let panels = root.split_evenly((1, 2));
    let t_max = series.iter().map(|s| s.2.len() as f64 * s.1).fold(1.0, f64::max);
    for (k, area) in panels.iter().enumerate() {
        let values = |s: &WorstSeries| -> Vec<f64> {
            if k == 0 {
                s.2.clone()
            } else {
                s.3.clone()
            }
        };
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for s in series {
            for v in values(s).into_iter().chain(if k == 0 { s.4.clone().unwrap_or_default() } else { vec![] }) {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        let pad = ((hi - lo) * 0.08).max(0.5);
        let mut chart = ChartBuilder::on(area)
            .caption(if k == 0 { "speed of the worst units" } else { "acceleration of the worst units" }, (FONT, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0f64..t_max, (lo - pad)..(hi + pad))
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(if k == 0 { "speed (m/s)" } else { "acceleration (m/s²)" })
            .label_style((FONT, 14))
            .draw()
            .map_err(e2s)?;
        for (i, s) in series.iter().enumerate() {
            let colour = PALETTE[(i + 1) % PALETTE.len()];
            let pts: Vec<(f64, f64)> = values(s).into_iter().enumerate().map(|(j, v)| (j as f64 * s.1, v)).collect();
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                .map_err(e2s)?
                .label(s.0.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(3)));
            if let (0, Some(log)) = (k, &s.4) {
                let pts: Vec<(f64, f64)> = log.iter().enumerate().map(|(j, v)| (j as f64 * s.1, *v)).collect();
                chart.draw_series(DashedLineSeries::new(pts, 6, 4, colour.stroke_width(1))).map_err(e2s)?;
            }
        }
        draw_legend(&mut chart, 13)?;
    }
    Ok(())
}

/// One point of a training curve.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingPoint {
    /// Training steps done (RL planners: environment transitions).
    pub step: f64,
    /// Validation loss (RL planners: minus the mean closed-loop return).
    pub val_loss: f64,
    /// RL planners: failures, colliding frames and mean return of the closed-loop validation.
    pub closed_loop: Option<[f64; 3]>,
}

/// One training curve: (planner, seed, points).
type TrainingCurve = (String, u64, Vec<TrainingPoint>);

/// The training curves of the checkpoints a run used: `DIR/training/*.json`, the manifests
/// `bench run` copies there (`planner`, `seed`, `curve[].step`, `curve[].val_loss`, and for the
/// RL planners `curve[].closed_loop`).
pub fn training_curves(dir: &Path) -> Result<Vec<TrainingCurve>, ReportError> {
    let folder = dir.join("training");
    let Ok(entries) = std::fs::read_dir(&folder) else { return Ok(Vec::new()) };
    let mut paths: Vec<PathBuf> =
        entries.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
    paths.sort();
    let mut out = Vec::new();
    for path in paths {
        let bad = |what: String| ReportError::Invalid { path: path.clone(), what };
        let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Io { path: path.clone(), source })?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let planner = v["planner"].as_str().ok_or_else(|| bad("no `planner`".into()))?.to_string();
        let seed = v["seed"].as_u64().ok_or_else(|| bad("no `seed`".into()))?;
        let points = v["curve"]
            .as_array()
            .ok_or_else(|| bad("no `curve`".into()))?
            .iter()
            .map(|p| match (p["step"].as_f64(), p["val_loss"].as_f64()) {
                (Some(step), Some(val_loss)) => {
                    let c = &p["closed_loop"];
                    let closed_loop =
                        match (c["failures"].as_f64(), c["collision_frames"].as_f64(), c["mean_return"].as_f64()) {
                            (Some(f), Some(k), Some(r)) => Some([f, k, r]),
                            _ => None,
                        };
                    Ok(TrainingPoint { step, val_loss, closed_loop })
                }
                _ => Err(bad(format!("curve point {p} lacks `step` or `val_loss`"))),
            })
            .collect::<Result<Vec<_>, _>>()?;
        out.push((planner, seed, points));
    }
    Ok(out)
}

/// A quantity drawn against training steps: caption, axis name, value of a point.
type Metric<'a> = (&'a str, &'a str, &'a dyn Fn(&TrainingPoint) -> Option<f64>);

/// One row of panels per metric, one column per planner, one line per seed.
fn draw_curves<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    curves: &[&TrainingCurve],
    metrics: &[Metric<'_>],
    x_desc: &str,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(e2s)?;
    let mut planners: Vec<&str> = curves.iter().map(|c| c.0.as_str()).collect();
    planners.dedup();
    let panels = root.split_evenly((metrics.len(), planners.len().max(1)));
    for (row, (caption, y_desc, value)) in metrics.iter().enumerate() {
        for (col, planner) in planners.iter().enumerate() {
            let area = &panels[row * planners.len() + col];
            let mine: Vec<(u64, Vec<(f64, f64)>)> = curves
                .iter()
                .filter(|c| c.0 == *planner)
                .map(|c| (c.1, c.2.iter().filter_map(|p| value(p).map(|v| (p.step, v))).collect()))
                .collect();
            let pts = mine.iter().flat_map(|c| c.1.iter());
            let x_max = pts.clone().map(|p| p.0).fold(1.0, f64::max);
            let y_max = pts.clone().map(|p| p.1).fold(1e-6, f64::max);
            let y_min = pts.map(|p| p.1).fold(0.0, f64::min);
            let pad = (y_max - y_min) * 0.08;
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{planner}: {caption}"), (FONT, 18))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0f64..x_max, (y_min - if y_min < 0.0 { pad } else { 0.0 })..(y_max + pad))
                .map_err(e2s)?;
            chart
                .configure_mesh()
                .x_labels(5)
                .x_label_formatter(&|x| {
                    if x.abs() >= 1000.0 {
                        format!("{:.0}k", x / 1000.0)
                    } else {
                        format!("{x:.0}")
                    }
                })
                .x_desc(x_desc)
                .y_desc(*y_desc)
                .label_style((FONT, 13))
                .draw()
                .map_err(e2s)?;
            for (i, (seed, line)) in mine.iter().enumerate() {
                let colour = PALETTE[(i + 1) % PALETTE.len()];
                chart
                    .draw_series(LineSeries::new(line.clone(), colour.stroke_width(2)))
                    .map_err(e2s)?
                    .label(format!("seed {seed}"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(3)));
            }
            draw_legend(&mut chart, 12)?;
        }
    }
    Ok(())
}

fn draw_training<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, curves: &[&TrainingCurve]) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    draw_curves(root, curves, &[("validation loss", "loss", &|p| Some(p.val_loss))], "training step")
}

/// The RL planners' closed-loop validation against environment steps (the paper's Fig. 4–5).
fn draw_rl_training<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, curves: &[&TrainingCurve]) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let metrics: [Metric<'_>; 3] = [
        ("validation failures", "Failure", &|p| p.closed_loop.map(|c| c[0])),
        ("colliding frames", "frames", &|p| p.closed_loop.map(|c| c[1])),
        ("mean return", "return", &|p| p.closed_loop.map(|c| c[2])),
    ];
    draw_curves(root, curves, &metrics, "environment steps")
}

/// The paired differences in failures against the reference, one row per planner, with their
/// 95 % bootstrap intervals and a line at no difference (a forest plot of `compare.md`).
fn draw_compare<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, c: &crate::compare::Comparison) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(e2s)?;
    let rows: Vec<(String, f64, f64, f64)> = c
        .rows
        .iter()
        .map(|(name, cells)| {
            let cell = &cells[0];
            let (m, s) = (cell.paired.mean_diff * cell.scale, cell.scale);
            let (lo, hi) = cell.paired.interval.map_or((m, m), |i| (i.lo * s, i.hi * s));
            (name.clone(), m, lo, hi)
        })
        .collect();
    let reach = rows.iter().flat_map(|r| [r.2.abs(), r.3.abs()]).fold(1.0f64, f64::max) * 1.1;
    let n = rows.len();
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("Failures per {} scenes, planner − {} (paired, 95 % bootstrap intervals)", c.scenes, c.reference),
            (FONT, 20),
        )
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(130)
        .build_cartesian_2d(-reach..reach, 0f64..n.max(1) as f64)
        .map_err(e2s)?;
    let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(n.max(1) * 2 + 1)
        .y_label_formatter(&|y| band(*y).and_then(|i| names.get(n.saturating_sub(1 + i)).cloned()).unwrap_or_default())
        .x_desc("Δ failures (lower: fewer than the reference)")
        .label_style((FONT, 15))
        .draw()
        .map_err(e2s)?;
    chart
        .draw_series(std::iter::once(PathElement::new(vec![(0.0, 0.0), (0.0, n as f64)], BLACK.mix(0.5))))
        .map_err(e2s)?;
    for (k, (_, m, lo, hi)) in rows.iter().enumerate() {
        let y = (n - 1 - k) as f64 + 0.5;
        let colour = PALETTE[(k + 1) % PALETTE.len()];
        chart
            .draw_series(std::iter::once(PathElement::new(vec![(*lo, y), (*hi, y)], colour.stroke_width(3))))
            .map_err(e2s)?;
        chart.draw_series(std::iter::once(Circle::new((*m, y), 5, colour.filled()))).map_err(e2s)?;
    }
    Ok(())
}

/// The performance profiles ([`crate::profiles`]), one panel per metric, one line per planner
/// with its 95 % bootstrap band.
fn draw_profiles<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    profiles: &[crate::profiles::Profile],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(e2s)?;
    let metrics = crate::profiles::metrics();
    let mut planners: Vec<&str> = Vec::new();
    for p in profiles {
        if !planners.contains(&p.planner.as_str()) {
            planners.push(&p.planner);
        }
    }
    let panels = root.split_evenly((1, metrics.len()));
    for (panel, m) in panels.iter().zip(&metrics) {
        // Counts hold their share up to the next count.
        let hi = m.thresholds.last().copied().unwrap_or(1.0) + if m.counts { 1.0 } else { 0.0 };
        let steps = |pts: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
            if !m.counts {
                return pts;
            }
            pts.iter().flat_map(|&(x, y)| [(x, y), (x + 1.0, y)]).collect()
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("share of runs with {}", m.label), (FONT, 17))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0f64..hi, 0f64..1.0)
            .map_err(e2s)?;
        chart.configure_mesh().label_style((FONT, 14)).draw().map_err(e2s)?;
        for p in profiles.iter().filter(|p| p.key == m.key) {
            let k = planners.iter().position(|q| *q == p.planner).unwrap_or(0);
            let colour = PALETTE[k % PALETTE.len()];
            let mut band = steps(p.points.iter().filter_map(|pt| pt.band.map(|b| (pt.threshold, b.hi))).collect());
            let mut lower = steps(p.points.iter().filter_map(|pt| pt.band.map(|b| (pt.threshold, b.lo))).collect());
            lower.reverse();
            band.extend(lower);
            if band.len() > 2 {
                chart.draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15).filled()))).map_err(e2s)?;
            }
            let line = steps(p.points.iter().map(|pt| (pt.threshold, pt.share)).collect());
            let series = chart.draw_series(LineSeries::new(line, colour.stroke_width(2))).map_err(e2s)?;
            if m.key == metrics[0].key {
                series
                    .label(p.planner.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
            }
        }
        if m.key == metrics[0].key {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 13))
                .draw()
                .map_err(e2s)?;
        }
    }
    Ok(())
}

/// Writes every plot of the run in `dir` under `DIR/plots/` (with `compare.md`'s forest plot
/// where `compare` is given, and the performance profiles); returns the files written, or the
/// reason plots were skipped.
pub fn write_plots(
    dir: &Path,
    agg: &Aggregate,
    compare: Option<&crate::compare::Comparison>,
    profiles: &[crate::profiles::Profile],
) -> Result<Result<Vec<PathBuf>, NoFont>, ReportError> {
    if let Err(why) = ensure_font() {
        return Ok(Err(why));
    }
    let out = dir.join("plots");
    std::fs::create_dir_all(&out).map_err(|source| ReportError::Io { path: out.clone(), source })?;
    let mut wrote = both(&out, "failures", &|r| draw_failures(r, agg), &|r| draw_failures(r, agg))?;
    if let Some(c) = compare.filter(|c| !c.rows.is_empty()) {
        wrote.extend(both(&out, "compare", &|r| draw_compare(r, c), &|r| draw_compare(r, c))?);
    }
    if !profiles.is_empty() {
        wrote.extend(both_sized(&out, "profiles", (1500, 480), &|r| draw_profiles(r, profiles), &|r| {
            draw_profiles(r, profiles)
        })?);
    }

    let mut actions = Vec::new();
    for (planner, _) in &agg.planners {
        let mut columns = frame_columns(dir, planner, &agg.seeds, &["accel_mps2", "yaw_rate_radps"])?;
        let yaw = columns.pop().expect("two columns");
        let acc = columns.pop().expect("two columns");
        actions.push((planner.clone(), acc, yaw));
    }
    wrote.extend(both(&out, "actions", &|r| draw_actions(r, &actions), &|r| draw_actions(r, &actions))?);

    let worst: Vec<WorstUnit> = crate::replay::worst_units(dir, 3)?;
    let has_log = agg.planners.iter().any(|(p, _)| p == crate::tables::REFERENCE_PLANNER);
    let scenes = crate::replay::scenes_of(dir, &worst)?;
    let mut series: Vec<WorstSeries> = Vec::new();
    for u in &worst {
        let sim = crate::replay::sim_frames(dir, &u.planner, u.seed, u.scene_index)?;
        let log = if has_log {
            Some(crate::replay::sim_frames(dir, crate::tables::REFERENCE_PLANNER, u.seed, u.scene_index)?.speed_mps)
        } else {
            None
        };
        let dt = scenes[&u.scene_index].dt_s;
        series.push((
            format!("#{} {} s{} scene {}", u.rank, u.planner, u.seed, u.scene_index),
            dt,
            sim.speed_mps,
            sim.accel_mps2,
            log,
        ));
    }
    if !series.is_empty() {
        wrote.extend(both(&out, "worst-speed", &|r| draw_worst(r, &series), &|r| draw_worst(r, &series))?);
    }
    let curves = training_curves(dir)?;
    let is_rl = |c: &&TrainingCurve| c.2.iter().any(|p| p.closed_loop.is_some());
    let imitation: Vec<&TrainingCurve> = curves.iter().filter(|c| !is_rl(c)).collect();
    if !imitation.is_empty() {
        wrote.extend(both(&out, "training", &|r| draw_training(r, &imitation), &|r| draw_training(r, &imitation))?);
    }
    let rl: Vec<&TrainingCurve> = curves.iter().filter(is_rl).collect();
    if !rl.is_empty() {
        let size = (360 * rl.iter().map(|c| &c.0).collect::<std::collections::BTreeSet<_>>().len() as u32 + 120, 900);
        wrote.extend(both_sized(&out, "rl-training", size, &|r| draw_rl_training(r, &rl), &|r| {
            draw_rl_training(r, &rl)
        })?);
    }
    Ok(Ok(wrote))
}

/// Writes `DIR/plots/sweep.{svg,png}`: one panel per metric of [`crate::sweep::SWEEP_METRICS`]
/// against the swept coefficient, mean ± std over seeds, one line per `series` entry.
pub fn write_sweep_plot(
    dir: &Path,
    sweep: &crate::sweep::Sweep,
    series: &[crate::sweep::SweepLine],
) -> Result<Result<Vec<PathBuf>, NoFont>, ReportError> {
    if let Err(why) = ensure_font() {
        return Ok(Err(why));
    }
    let out = dir.join("plots");
    std::fs::create_dir_all(&out).map_err(|source| ReportError::Io { path: out.clone(), source })?;
    Ok(Ok(both_sized(&out, "sweep", (1500, 420), &|r| draw_sweep(r, sweep, series), &|r| {
        draw_sweep(r, sweep, series)
    })?))
}

fn draw_sweep<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    sweep: &crate::sweep::Sweep,
    series: &[crate::sweep::SweepLine],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(e2s)?;
    let metrics = crate::sweep::SWEEP_METRICS;
    let panels = root.split_evenly((1, metrics.len()));
    for (j, ((_, heading), area)) in metrics.iter().zip(panels.iter()).enumerate() {
        let pts = series.iter().flat_map(|s| s.1.iter().map(move |p| (p.0, p.1[j])));
        let x_min = pts.clone().map(|p| p.0).fold(f64::INFINITY, f64::min).min(0.0);
        let x_max = pts.clone().map(|p| p.0).fold(1e-6, f64::max);
        let y_max = pts.map(|p| p.1 .0 + p.1 .1).fold(1e-6, f64::max) * 1.12;
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{}: {heading}", sweep.planner), (FONT, 17))
            .margin(10)
            .x_label_area_size(38)
            .y_label_area_size(50)
            .build_cartesian_2d(x_min..x_max * 1.05, 0f64..y_max)
            .map_err(e2s)?;
        chart.configure_mesh().x_labels(6).x_desc(sweep.x.as_str()).label_style((FONT, 13)).draw().map_err(e2s)?;
        for (i, (label, line)) in series.iter().enumerate() {
            let colour = PALETTE[(i + 1) % PALETTE.len()];
            let xy: Vec<(f64, f64)> = line.iter().map(|p| (p.0, p.1[j].0)).collect();
            chart
                .draw_series(LineSeries::new(xy.clone(), colour.stroke_width(2)))
                .map_err(e2s)?
                .label(if label.is_empty() { sweep.planner.clone() } else { label.clone() })
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(3)));
            chart.draw_series(xy.iter().map(|p| Circle::new(*p, 4, colour.filled()))).map_err(e2s)?;
            chart
                .draw_series(line.iter().filter(|p| p.1[j].1 > 0.0).map(|p| {
                    let (m, s) = p.1[j];
                    PathElement::new(vec![(p.0, m - s), (p.0, m + s)], colour.stroke_width(1))
                }))
                .map_err(e2s)?;
        }
        draw_legend(&mut chart, 12)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_keeps_values_just_below_the_top_in_the_last_bin() {
        let (lo, hi, bins) = (-6.0f64, 6.0f64, 60);
        let just_below = f64::from_bits(hi.to_bits() - 1);
        assert_eq!(((just_below - lo) / ((hi - lo) / bins as f64)) as usize, bins, "the case that rounds up");
        let d = density(&[lo, just_below, hi, 0.1], lo, hi, bins);
        assert_eq!(d.len(), bins);
        let w = (hi - lo) / bins as f64;
        let counts: Vec<f64> = d.iter().map(|(_, p)| p * 4.0 * w).collect();
        assert!((counts[0] - 1.0).abs() < 1e-9 && (counts[bins - 1] - 1.0).abs() < 1e-9);
        assert!((counts.iter().sum::<f64>() - 3.0).abs() < 1e-9, "hi itself is outside");
    }
}
