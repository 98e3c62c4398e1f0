//! The results schema: one parquet file of scene rows and one of frame rows per
//! (planner, seed) unit, written atomically, read back for resuming and reporting.
//!
//! `{planner}` in a file name is [`file_key`]: the planner's name where it is short and made of
//! `[A-Za-z0-9_-]` alone, else a readable form of it with a hash of the whole name, so two
//! planners never share files (`exec:p.py a b` and `exec:p.py a_b` are two planners).
//!
//! `DIR/blocks/{planner}-seed{seed}-scenes{first}-{end}.{scenes,frames}.parquet` — the same two
//! files for one work unit (a block of consecutive scenes), written as each unit finishes; the
//! unit files below are assembled from them once every block of a (planner, seed) is there.
//! `DIR/units/{planner}-seed{seed}.scenes.parquet` — one row per scene, every scene metric
//! (columns named as the fields of [`SceneMetrics`], `class_frames` as `stopped_ego_frames`,
//! `stopped_agent_frames`, `active_front_frames`, `active_rear_frames`, `active_lateral_frames`;
//! plus `scene_index`, `scene_id`, `error`).
//! `DIR/units/{planner}-seed{seed}.frames.parquet` — one row per simulated frame: `scene_index`,
//! `frame`, the simulated pose (`x_m`, `y_m`, `yaw_rad`) and every frame metric.
//! The frames file is written first and the scenes file last, each to a `.tmp` name then renamed,
//! so a scenes file exists only for a complete unit.

use std::fs::File;
use std::path::{Path, PathBuf};

use polars::prelude::*;
use polars_io::prelude::ParquetWriter;

use crate::metrics::SceneMetrics;
use crate::runner::SceneRun;
use crate::shard::Block;

/// Errors reading or writing result files.
#[derive(Debug, thiserror::Error)]
pub enum ResultsError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a valid result file.
    #[error("{path}: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
}

/// One scene row of a unit file.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneRow {
    /// Index of the scene in its set.
    pub scene_index: usize,
    /// Scene id.
    pub scene_id: String,
    /// Why the scene failed to simulate to its end, if it did.
    pub error: Option<String>,
    /// Scene metrics.
    pub metrics: SceneMetrics,
}

/// Longest planner name used as its own file key; longer ones are shortened and hashed.
const PLAIN_KEY_MAX: usize = 64;

/// The key of `planner`'s files: one key per planner name, never shared by two names. A name of
/// at most 64 characters of `[A-Za-z0-9_-]` is its own key (`idm`, `bc-perturb`); any other is
/// its first 48 characters with the others mapped to `_`, then `.` and the first 16 hex digits of
/// the SHA-256 of the whole name. No plain key holds a `.`, so the two kinds never meet.
pub fn file_key(planner: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
    if !planner.is_empty() && planner.len() <= PLAIN_KEY_MAX && planner.chars().all(plain) {
        return planner.to_string();
    }
    let digest = scenarios::digest::sha256_hex(planner.as_bytes());
    let hex = &digest[..16];
    let readable: String = planner.chars().take(48).map(|c| if plain(c) { c } else { '_' }).collect();
    format!("{readable}.{hex}")
}

/// File names of a (planner, seed) unit: every scene of the set, assembled from its blocks.
pub fn unit_files(dir: &Path, planner: &str, seed: u64) -> (PathBuf, PathBuf) {
    let safe = file_key(planner);
    let base = dir.join("units");
    (base.join(format!("{safe}-seed{seed}.scenes.parquet")), base.join(format!("{safe}-seed{seed}.frames.parquet")))
}

/// File names of one work unit (a block of scenes of a planner and seed), under `DIR/blocks/`.
pub fn block_files(dir: &Path, planner: &str, seed: u64, block: Block) -> (PathBuf, PathBuf) {
    let stem = format!("{}-seed{seed}-scenes{:05}-{:05}", file_key(planner), block.first, block.end);
    let base = dir.join("blocks");
    (base.join(format!("{stem}.scenes.parquet")), base.join(format!("{stem}.frames.parquet")))
}

/// The SHA-256 of a file, as lowercase hex: what a run's manifest records of each result file
/// when it is written, and checks before the file is read again.
pub fn file_sha256(path: &Path) -> Result<String, ResultsError> {
    scenarios::digest::file_sha256_hex(path).map_err(|source| ResultsError::Io { path: path.to_path_buf(), source })
}

/// Reads a parquet file whole. A damaged file is an error naming it: polars' own panics on some
/// damaged footers are caught ([`scenarios::parquet`]), so no bit flip can end the process.
pub fn read_parquet(path: &Path) -> Result<DataFrame, ResultsError> {
    read_parquet_columns(path, None)
}

/// [`read_parquet`] of the columns named (all with `None`).
pub fn read_parquet_columns(path: &Path, columns: Option<&[&str]>) -> Result<DataFrame, ResultsError> {
    let f = File::open(path).map_err(|source| ResultsError::Io { path: path.to_path_buf(), source })?;
    scenarios::parquet::read(f, columns)
        .map_err(|e| ResultsError::Invalid { path: path.to_path_buf(), what: e.to_string() })
}

/// Writes the (planner, seed) unit files by concatenating its block files in order (frames first,
/// scenes last, like [`write_unit`]).
pub fn assemble_unit(dir: &Path, planner: &str, seed: u64, blocks: &[Block]) -> Result<(), ResultsError> {
    let (scenes_path, frames_path) = unit_files(dir, planner, seed);
    for (k, target) in [(1usize, &frames_path), (0, &scenes_path)] {
        let mut out: Option<DataFrame> = None;
        for b in blocks {
            let files = block_files(dir, planner, seed, *b);
            let path = if k == 0 { files.0 } else { files.1 };
            let df = read_parquet(&path)?;
            match out.as_mut() {
                None => out = Some(df),
                Some(acc) => {
                    acc.vstack_mut(&df)
                        .map_err(|e| ResultsError::Invalid { path: path.clone(), what: e.to_string() })?;
                }
            }
        }
        let mut df =
            out.ok_or_else(|| ResultsError::Invalid { path: target.clone(), what: "no block to assemble".into() })?;
        df.rechunk_mut();
        write_atomic(target, &mut df)?;
    }
    Ok(())
}

fn write_atomic(path: &Path, df: &mut DataFrame) -> Result<(), ResultsError> {
    scenarios::atomic::write_with(path, |f| {
        ParquetWriter::new(f).finish(df).map(|_| ()).map_err(|e| std::io::Error::other(format!("writing parquet: {e}")))
    })
    .map_err(|source| ResultsError::Io { path: path.to_path_buf(), source })
}

macro_rules! col {
    ($name:expr, $rows:expr, $f:expr) => {
        Column::new($name.into(), $rows.iter().map($f).collect::<Vec<_>>())
    };
}

/// Writes a finished unit: frames first, then scenes (whose presence marks the unit complete).
pub fn write_unit(dir: &Path, planner: &str, seed: u64, runs: &[SceneRun]) -> Result<(), ResultsError> {
    let (scenes_path, frames_path) = unit_files(dir, planner, seed);
    write_runs(&scenes_path, &frames_path, runs)
}

/// Writes a finished work unit (one block of scenes) under `DIR/blocks/`.
pub fn write_block(dir: &Path, planner: &str, seed: u64, block: Block, runs: &[SceneRun]) -> Result<(), ResultsError> {
    let (scenes_path, frames_path) = block_files(dir, planner, seed, block);
    write_runs(&scenes_path, &frames_path, runs)
}

/// Writes the rows of `runs` to a frames file, then a scenes file.
fn write_runs(scenes_path: &Path, frames_path: &Path, runs: &[SceneRun]) -> Result<(), ResultsError> {
    let (scenes_path, frames_path) = (scenes_path.to_path_buf(), frames_path.to_path_buf());
    let mut rows: Vec<(usize, &crate::metrics::FrameMetrics, &crate::kinematics::EgoPose)> = Vec::new();
    for r in runs {
        for (f, p) in r.frames.iter().zip(&r.poses) {
            rows.push((r.scene_index, f, p));
        }
    }
    let mut frames = DataFrame::new(
        rows.len(),
        vec![
            col!("scene_index", rows, |r| r.0 as u64),
            col!("frame", rows, |r| r.1.frame as u64),
            col!("x_m", rows, |r| r.2.position.x),
            col!("y_m", rows, |r| r.2.position.y),
            col!("yaw_rad", rows, |r| r.2.yaw_rad),
            col!("displacement_m", rows, |r| r.1.displacement_m),
            col!("d2r_m", rows, |r| r.1.d2r_m),
            col!("collision", rows, |r| r.1.collision.map(|c| c.name())),
            col!("collision_track_id", rows, |r| r.1.collision_track_id),
            col!("collision_class", rows, |r| r.1.collision_class.map(|c| c.name())),
            col!("at_fault", rows, |r| r.1.at_fault),
            col!("ttc_s", rows, |r| r.1.ttc_s),
            col!("off_road", rows, |r| r.1.off_road),
            col!("speed_mps", rows, |r| r.1.speed_mps),
            col!("accel_mps2", rows, |r| r.1.accel_mps2),
            col!("jerk_mps3", rows, |r| r.1.jerk_mps3),
            col!("yaw_rate_radps", rows, |r| r.1.yaw_rate_radps),
            col!("lat_accel_mps2", rows, |r| r.1.lat_accel_mps2),
            col!("progress_m", rows, |r| r.1.progress_m),
        ],
    )
    .map_err(|e| ResultsError::Invalid { path: frames_path.clone(), what: e.to_string() })?;
    write_atomic(&frames_path, &mut frames)?;
    let mut scenes = DataFrame::new(
        runs.len(),
        vec![
            col!("scene_index", runs, |r| r.scene_index as u64),
            col!("scene_id", runs, |r| r.scene_id.clone()),
            col!("error", runs, |r| r.error.clone()),
            col!("frames", runs, |r| r.metrics.frames as u64),
            col!("ade_m", runs, |r| r.metrics.ade_m),
            col!("fde_m", runs, |r| r.metrics.fde_m),
            col!("d2r_mean_m", runs, |r| r.metrics.d2r_mean_m),
            col!("d2r_max_m", runs, |r| r.metrics.d2r_max_m),
            col!("d2r_fail", runs, |r| r.metrics.d2r_fail),
            col!("cf_frames", runs, |r| r.metrics.cf_frames as u64),
            col!("cr_frames", runs, |r| r.metrics.cr_frames as u64),
            col!("cs_frames", runs, |r| r.metrics.cs_frames as u64),
            col!("at_fault_frames", runs, |r| r.metrics.at_fault_frames as u64),
            col!("stopped_ego_frames", runs, |r| r.metrics.class_frames[0] as u64),
            col!("stopped_agent_frames", runs, |r| r.metrics.class_frames[1] as u64),
            col!("active_front_frames", runs, |r| r.metrics.class_frames[2] as u64),
            col!("active_rear_frames", runs, |r| r.metrics.class_frames[3] as u64),
            col!("active_lateral_frames", runs, |r| r.metrics.class_frames[4] as u64),
            col!("ttc_frames", runs, |r| r.metrics.ttc_frames as u64),
            col!("ttc_min_s", runs, |r| r.metrics.ttc_min_s),
            col!("off_road_frames", runs, |r| r.metrics.off_road_frames as u64),
            col!("agents_log_deviation_m", runs, |r| r.metrics.agents_log_deviation_m),
            col!("acc_abs_mean_mps2", runs, |r| r.metrics.acc_abs_mean_mps2),
            col!("acc_over_2_frames", runs, |r| r.metrics.acc_over_2_frames as u64),
            col!("acc_frames", runs, |r| r.metrics.acc_frames as u64),
            col!("passive", runs, |r| r.metrics.passive),
            col!("aggressive", runs, |r| r.metrics.aggressive),
            col!("comfortable", runs, |r| r.metrics.comfortable),
            col!("jerk_abs_max_mps3", runs, |r| r.metrics.jerk_abs_max_mps3),
            col!("yaw_rate_abs_max_radps", runs, |r| r.metrics.yaw_rate_abs_max_radps),
            col!("lat_accel_abs_max_mps2", runs, |r| r.metrics.lat_accel_abs_max_mps2),
            col!("progress_m", runs, |r| r.metrics.progress_m),
            col!("progress_ratio", runs, |r| r.metrics.progress_ratio),
        ],
    )
    .map_err(|e| ResultsError::Invalid { path: scenes_path.clone(), what: e.to_string() })?;
    write_atomic(&scenes_path, &mut scenes)
}

/// Reads the scene rows of a unit file.
pub fn read_scenes(path: &Path) -> Result<Vec<SceneRow>, ResultsError> {
    let invalid = |what: String| ResultsError::Invalid { path: path.to_path_buf(), what };
    let df = read_parquet(path)?;
    let err = |e: PolarsError| invalid(e.to_string());
    // Every column but `error` must be complete: a unit with holes is not a finished unit.
    fn complete<T>(name: &str, values: Vec<Option<T>>) -> Result<Vec<T>, String> {
        let n = values.len();
        let out: Vec<T> = values.into_iter().flatten().collect();
        if out.len() == n {
            Ok(out)
        } else {
            Err(format!("column `{name}` has {} missing values", n - out.len()))
        }
    }
    let f64s = |name: &str| -> Result<Vec<f64>, ResultsError> {
        let ca = df.column(name).map_err(err)?.f64().map_err(err)?;
        complete(name, (0..ca.len()).map(|i| ca.get(i)).collect()).map_err(invalid)
    };
    let u64s = |name: &str| -> Result<Vec<usize>, ResultsError> {
        let ca = df.column(name).map_err(err)?.u64().map_err(err)?;
        complete(name, (0..ca.len()).map(|i| ca.get(i).map(|v| v as usize)).collect()).map_err(invalid)
    };
    let bools = |name: &str| -> Result<Vec<bool>, ResultsError> {
        let ca = df.column(name).map_err(err)?.bool().map_err(err)?;
        complete(name, (0..ca.len()).map(|i| ca.get(i)).collect()).map_err(invalid)
    };
    let strs = |name: &str| -> Result<Vec<Option<String>>, ResultsError> {
        let ca = df.column(name).map_err(err)?.str().map_err(err)?;
        Ok((0..ca.len()).map(|i| ca.get(i).map(str::to_string)).collect())
    };
    let (index, ids, errors) = (u64s("scene_index")?, strs("scene_id")?, strs("error")?);
    let (frames, ade, fde, d2r_mean, d2r_max, d2r_fail) =
        (u64s("frames")?, f64s("ade_m")?, f64s("fde_m")?, f64s("d2r_mean_m")?, f64s("d2r_max_m")?, bools("d2r_fail")?);
    let (cf, cr, cs) = (u64s("cf_frames")?, u64s("cr_frames")?, u64s("cs_frames")?);
    let at_fault = u64s("at_fault_frames")?;
    let classes = [
        u64s("stopped_ego_frames")?,
        u64s("stopped_agent_frames")?,
        u64s("active_front_frames")?,
        u64s("active_rear_frames")?,
        u64s("active_lateral_frames")?,
    ];
    let (ttc_frames, ttc_min) = (u64s("ttc_frames")?, f64s("ttc_min_s")?);
    let deviation = f64s("agents_log_deviation_m")?;
    let off_road = u64s("off_road_frames")?;
    let (acc_mean, acc_over, acc_frames) =
        (f64s("acc_abs_mean_mps2")?, u64s("acc_over_2_frames")?, u64s("acc_frames")?);
    let (passive, aggressive, comfortable) = (bools("passive")?, bools("aggressive")?, bools("comfortable")?);
    let (jerk, yaw, lat) =
        (f64s("jerk_abs_max_mps3")?, f64s("yaw_rate_abs_max_radps")?, f64s("lat_accel_abs_max_mps2")?);
    let (progress, ratio) = (f64s("progress_m")?, f64s("progress_ratio")?);
    Ok((0..df.height())
        .map(|i| SceneRow {
            scene_index: index[i],
            scene_id: ids[i].clone().unwrap_or_default(),
            error: errors[i].clone(),
            metrics: SceneMetrics {
                frames: frames[i],
                ade_m: ade[i],
                fde_m: fde[i],
                d2r_mean_m: d2r_mean[i],
                d2r_max_m: d2r_max[i],
                d2r_fail: d2r_fail[i],
                cf_frames: cf[i],
                cr_frames: cr[i],
                cs_frames: cs[i],
                at_fault_frames: at_fault[i],
                class_frames: std::array::from_fn(|k| classes[k][i]),
                ttc_frames: ttc_frames[i],
                ttc_min_s: ttc_min[i],
                agents_log_deviation_m: deviation[i],
                off_road_frames: off_road[i],
                acc_abs_mean_mps2: acc_mean[i],
                acc_over_2_frames: acc_over[i],
                acc_frames: acc_frames[i],
                passive: passive[i],
                aggressive: aggressive[i],
                comfortable: comfortable[i],
                jerk_abs_max_mps3: jerk[i],
                yaw_rate_abs_max_radps: yaw[i],
                lat_accel_abs_max_mps2: lat[i],
                progress_m: progress[i],
                progress_ratio: ratio[i],
            },
        })
        .collect())
}

/// Scene rows of runs just simulated (the same rows [`read_scenes`] gives back from the file).
pub fn rows_of(runs: &[SceneRun]) -> Vec<SceneRow> {
    runs.iter()
        .map(|r| SceneRow {
            scene_index: r.scene_index,
            scene_id: r.scene_id.clone(),
            error: r.error.clone(),
            metrics: r.metrics.clone(),
        })
        .collect()
}
