//! Lyft Level 5 (l5kit) datasets: a zarr v2 group with `scenes`, `frames`, `agents` and
//! `traffic_light_faces`, read chunk by chunk so memory stays bounded on a tens-of-GB
//! `train.zarr`.
//!
//! Conversion into the scene model:
//! - a scene per row of `scenes`; its frames are `frame_index_interval`; `dt_s` is the mean step
//!   of the frame timestamps (ns in the file), and `timestamp_s` counts from the scene's first frame;
//! - the ego: `ego_translation` x, y and the yaw of `ego_rotation` (atan2(R₁₀, R₀₀)); its speed is
//!   not logged, so it is the distance to the next frame's position over dt (the last frame repeats
//!   the one before); the ego box is l5kit's 4.87 m × 1.85 m;
//! - agents: every row of the frame's `agent_index_interval`, in file order (l5kit's collision
//!   check visits every row, so results match it), with `extent` (length, width), `yaw`,
//!   `velocity` and `track_id`. The kind is the most likely of the 13 road-user labels (CAR … ANIMAL)
//!   when their probabilities sum to more than [`ROAD_USER_THRESHOLD`] (l5kit's
//!   `filter_agents_threshold`), else `other`;
//! - traffic lights: each lane listing a traffic light among its controls gets, per frame, the
//!   colour of that light's active face (`traffic_light_face_status[ACTIVE]` > 0.5; red before
//!   yellow before green when several are active), or `unknown` when no face is active; lights the
//!   map does not know are dropped;
//!
//! The map is the dataset's `semantic_map.pb` with `meta.json` ([`semantic_map`]), looked up
//! beside the zarr or in the dataset root; without them scenes get an empty map.

pub mod semantic_map;
mod zarr;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::geometry::Point;
use crate::map::{Map, MapData};
use crate::model::{AgentKind, AgentState, EgoState, Extent, Frame, Scene, SceneOrigin};
use crate::SceneError;

use zarr::{f32_at, f64_at, i64_at, u64_at, utf32_at, RecordArray};

/// Dataset name in scene origins.
pub const DATASET: &str = "lyft-l5";
/// Σ p over the 13 road-user labels above which an agent row gets a road-user kind.
pub const ROAD_USER_THRESHOLD: f64 = 0.5;

/// The label names l5kit's `.zattrs` lists, in index order.
const LABELS: [&str; 17] = [
    "PERCEPTION_LABEL_NOT_SET",
    "PERCEPTION_LABEL_UNKNOWN",
    "PERCEPTION_LABEL_DONTCARE",
    "PERCEPTION_LABEL_CAR",
    "PERCEPTION_LABEL_VAN",
    "PERCEPTION_LABEL_TRAM",
    "PERCEPTION_LABEL_BUS",
    "PERCEPTION_LABEL_TRUCK",
    "PERCEPTION_LABEL_EMERGENCY_VEHICLE",
    "PERCEPTION_LABEL_OTHER_VEHICLE",
    "PERCEPTION_LABEL_BICYCLE",
    "PERCEPTION_LABEL_MOTORCYCLE",
    "PERCEPTION_LABEL_CYCLIST",
    "PERCEPTION_LABEL_MOTORCYCLIST",
    "PERCEPTION_LABEL_PEDESTRIAN",
    "PERCEPTION_LABEL_ANIMAL",
    "AVRESEARCH_LABEL_DONTCARE",
];

/// The kind of a road-user label index (3…15).
fn kind_of_label(i: usize) -> AgentKind {
    match i {
        3 | 4 | 8 => AgentKind::Car,
        5 | 6 => AgentKind::Bus,
        7 | 9 => AgentKind::Truck,
        10 | 12 => AgentKind::Cyclist,
        14 => AgentKind::Pedestrian,
        _ => AgentKind::Other,
    }
}

/// The kind of an agent row from its 17 label probabilities.
pub fn kind_from_probabilities(p: &[f32; 17]) -> AgentKind {
    let road: f64 = p[3..=15].iter().map(|x| *x as f64).sum();
    if road <= ROAD_USER_THRESHOLD {
        return AgentKind::Other;
    }
    let best = (3..=15).max_by(|a, b| p[*a].total_cmp(&p[*b]).then(b.cmp(a))).expect("non-empty range");
    kind_of_label(best)
}

fn corrupt(path: &Path, what: impl Into<String>) -> SceneError {
    SceneError::Corrupt { path: path.to_path_buf(), what: what.into() }
}

fn from_zarr((path, what): (PathBuf, String)) -> SceneError {
    SceneError::Corrupt { path, what }
}

/// The semantic map and `meta.json` of a dataset: beside the zarr (as in l5kit's test
/// artefacts) or in the dataset root one level up (`scenes/x.zarr`, `semantic_map/semantic_map.pb`).
/// A `semantic_map.pb` found without its `meta.json` (which places it in the world frame) is an
/// error naming the missing file; `None` when there is no map at all.
fn find_map(zarr_dir: &Path) -> Result<Option<(PathBuf, PathBuf)>, SceneError> {
    let Some(parent) = zarr_dir.parent() else { return Ok(None) };
    for root in [Some(parent), parent.parent()].into_iter().flatten() {
        let meta = root.join("meta.json");
        for pb in [root.join("semantic_map.pb"), root.join("semantic_map").join("semantic_map.pb")] {
            if pb.exists() && meta.exists() {
                return Ok(Some((pb, meta)));
            }
            if pb.exists() {
                return Err(SceneError::Io {
                    path: meta,
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        format!("missing: {} needs it to place the map in the world frame", pb.display()),
                    ),
                });
            }
        }
    }
    Ok(None)
}

/// The zarr of `path`: `path` itself when it is a zarr group, else the one `.zarr` folder inside it
/// (so `l5kit:DIR` may name the dataset folder holding the `.zarr`, `meta.json` and the map).
pub fn zarr_dir(path: &Path) -> PathBuf {
    if path.join(".zgroup").exists() {
        return path.to_path_buf();
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(path)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "zarr") && p.join(".zgroup").exists())
        .collect();
    found.sort();
    if found.len() == 1 {
        found.remove(0)
    } else {
        path.to_path_buf()
    }
}

/// Number of scenes in an l5kit zarr dataset.
pub fn count_scenes(zarr_dir: &Path) -> Result<usize, SceneError> {
    Ok(RecordArray::open(&zarr_dir.join("scenes")).map_err(from_zarr)?.len)
}

/// Reads every scene of the l5kit zarr dataset at `zarr_dir`, handing each to `visit` in order;
/// the map is looked up beside the zarr or in the dataset root.
pub fn read_scenes(zarr_dir: &Path, visit: impl FnMut(Scene) -> Result<(), SceneError>) -> Result<usize, SceneError> {
    read_scenes_with_map(zarr_dir, None, visit)
}

/// [`read_scenes`] with the `semantic_map.pb` and `meta.json` given (else looked up).
pub fn read_scenes_with_map(
    zarr_dir: &Path,
    map_files: Option<(&Path, &Path)>,
    mut visit: impl FnMut(Scene) -> Result<(), SceneError>,
) -> Result<usize, SceneError> {
    let attrs_path = zarr_dir.join(".zattrs");
    let attrs: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&attrs_path).map_err(|source| SceneError::Io { path: attrs_path.clone(), source })?,
    )
    .map_err(|e| corrupt(&attrs_path, format!("bad JSON: {e}")))?;
    let labels: Vec<&str> =
        attrs["labels"].as_array().map(|a| a.iter().filter_map(|v| v.as_str()).collect()).unwrap_or_default();
    if labels != LABELS {
        return Err(corrupt(&attrs_path, format!("expected l5kit's 17 perception labels, found {labels:?}")));
    }
    let mut scenes = RecordArray::open(&zarr_dir.join("scenes")).map_err(from_zarr)?;
    let mut frames = RecordArray::open(&zarr_dir.join("frames")).map_err(from_zarr)?;
    let mut agents = RecordArray::open(&zarr_dir.join("agents")).map_err(from_zarr)?;
    let sc_interval = scenes.field("frame_index_interval", "<i8", &[2]).map_err(from_zarr)?;
    let sc_host = scenes.field("host", "<U16", &[]).map_err(from_zarr)?;
    let fr_ts = frames.field("timestamp", "<i8", &[]).map_err(from_zarr)?;
    let fr_agents = frames.field("agent_index_interval", "<i8", &[2]).map_err(from_zarr)?;
    let fr_trans = frames.field("ego_translation", "<f8", &[3]).map_err(from_zarr)?;
    let fr_rot = frames.field("ego_rotation", "<f8", &[3, 3]).map_err(from_zarr)?;
    let ag_centroid = agents.field("centroid", "<f8", &[2]).map_err(from_zarr)?;
    let ag_extent = agents.field("extent", "<f4", &[3]).map_err(from_zarr)?;
    let ag_yaw = agents.field("yaw", "<f4", &[]).map_err(from_zarr)?;
    let ag_vel = agents.field("velocity", "<f4", &[2]).map_err(from_zarr)?;
    let ag_track = agents.field("track_id", "<u8", &[]).map_err(from_zarr)?;
    let ag_labels = agents.field("label_probabilities", "<f4", &[LABELS.len()]).map_err(from_zarr)?;
    let found = if map_files.is_some() { None } else { find_map(zarr_dir)? };
    let map_files = map_files.or(found.as_ref().map(|(pb, meta)| (pb.as_path(), meta.as_path())));
    let (map_data, links) = match map_files {
        Some((pb, meta)) => semantic_map::read(pb, meta)?,
        None => {
            tracing::warn!(
                "{}: no semantic_map.pb (looked beside the zarr, in {}, and in its semantic_map/); scenes get an empty map",
                zarr_dir.display(),
                zarr_dir.parent().and_then(Path::parent).map(|p| p.display().to_string()).unwrap_or_default()
            );
            let empty = MapData {
                id: format!("{DATASET}:{}", zarr_dir.display()),
                lanes: vec![],
                crosswalks: vec![],
                stop_lines: vec![],
                ..Default::default()
            };
            (empty, semantic_map::LightLinks::default())
        }
    };
    let map = Arc::new(Map::new(map_data));
    let mut faces = RecordArray::open(&zarr_dir.join("traffic_light_faces")).map_err(from_zarr)?;
    let tl_face = faces.field("face_id", "<U16", &[]).map_err(from_zarr)?;
    let tl_light = faces.field("traffic_light_id", "<U16", &[]).map_err(from_zarr)?;
    let tl_status = faces.field("traffic_light_face_status", "<f4", &[3]).map_err(from_zarr)?;
    let fr_faces = frames.field("traffic_light_faces_index_interval", "<i8", &[2]).map_err(from_zarr)?;
    let file = zarr_dir.display().to_string();
    for s in 0..scenes.len {
        let rec = scenes.record(s).map_err(from_zarr)?;
        let (f0, f1) = (i64_at(&rec, sc_interval), i64_at(&rec, sc_interval + 8));
        let host = utf32_at(&rec, sc_host, 16);
        if f0 < 0 || f1 <= f0 || f1 as usize > frames.len {
            return Err(corrupt(
                &zarr_dir.join("scenes"),
                format!("scene {s}: frame_index_interval [{f0}, {f1}) outside the {} frames", frames.len),
            ));
        }
        let mut out_frames: Vec<Frame> = Vec::with_capacity((f1 - f0) as usize);
        let mut stamps: Vec<i64> = Vec::with_capacity(out_frames.capacity());
        for f in f0 as usize..f1 as usize {
            let fr = frames.record(f).map_err(from_zarr)?;
            let (a0, a1) = (i64_at(&fr, fr_agents), i64_at(&fr, fr_agents + 8));
            if a0 < 0 || a1 < a0 || a1 as usize > agents.len {
                return Err(corrupt(
                    &zarr_dir.join("frames"),
                    format!("frame {f}: agent_index_interval [{a0}, {a1}) outside the {} agents", agents.len),
                ));
            }
            let ts = i64_at(&fr, fr_ts);
            if stamps.last().is_some_and(|last| ts <= *last) {
                return Err(corrupt(
                    &zarr_dir.join("frames"),
                    format!("frame {f}: timestamp {ts} ns does not increase"),
                ));
            }
            stamps.push(ts);
            let position = Point::new(f64_at(&fr, fr_trans), f64_at(&fr, fr_trans + 8));
            if !(position.x.is_finite() && position.y.is_finite()) {
                return Err(corrupt(
                    &zarr_dir.join("frames"),
                    format!("frame {f}: ego_translation {position:?} is not finite"),
                ));
            }
            let (r00, r10) = (f64_at(&fr, fr_rot), f64_at(&fr, fr_rot + 3 * 8));
            let mut frame_agents = Vec::with_capacity((a1 - a0) as usize);
            for a in a0 as usize..a1 as usize {
                let ag = agents.record(a).map_err(from_zarr)?;
                let mut p = [0f32; 17];
                for (k, v) in p.iter_mut().enumerate() {
                    *v = f32_at(&ag, ag_labels + 4 * k);
                }
                let c = (f64_at(&ag, ag_centroid), f64_at(&ag, ag_centroid + 8));
                if !(c.0.is_finite() && c.1.is_finite()) {
                    return Err(corrupt(
                        &zarr_dir.join("agents"),
                        format!("agent row {a}: centroid {c:?} is not finite"),
                    ));
                }
                frame_agents.push(AgentState {
                    track_id: u64_at(&ag, ag_track),
                    kind: kind_from_probabilities(&p),
                    centroid: Point::new(f64_at(&ag, ag_centroid), f64_at(&ag, ag_centroid + 8)),
                    yaw_rad: f32_at(&ag, ag_yaw) as f64,
                    extent: Extent {
                        length_m: f32_at(&ag, ag_extent) as f64,
                        width_m: f32_at(&ag, ag_extent + 4) as f64,
                    },
                    velocity_mps: Point::new(f32_at(&ag, ag_vel) as f64, f32_at(&ag, ag_vel + 4) as f64),
                });
            }
            let (t0, t1) = (i64_at(&fr, fr_faces), i64_at(&fr, fr_faces + 8));
            if t0 < 0 || t1 < t0 || t1 as usize > faces.len {
                return Err(corrupt(
                    &zarr_dir.join("frames"),
                    format!(
                        "frame {f}: traffic_light_faces_index_interval [{t0}, {t1}) outside the {} faces",
                        faces.len
                    ),
                ));
            }
            let mut frame_faces = Vec::with_capacity((t1 - t0) as usize);
            if !links.lanes_of_light.is_empty() {
                for k in t0 as usize..t1 as usize {
                    let r = faces.record(k).map_err(from_zarr)?;
                    frame_faces.push((
                        utf32_at(&r, tl_face, 16),
                        utf32_at(&r, tl_light, 16),
                        f32_at(&r, tl_status) > 0.5,
                    ));
                }
            }
            out_frames.push(Frame {
                timestamp_s: (ts - stamps[0]) as f64 * 1e-9,
                ego: EgoState { position, yaw_rad: r10.atan2(r00), speed_mps: 0.0 },
                agents: frame_agents,
                traffic_lights: links.lane_lights(&frame_faces),
            });
        }
        let n = out_frames.len();
        let dt = if n > 1 { (stamps[n - 1] - stamps[0]) as f64 * 1e-9 / (n - 1) as f64 } else { 0.1 };
        for k in 0..n {
            let (a, b) = if k + 1 < n { (k, k + 1) } else { (k.saturating_sub(1), k) };
            out_frames[k].ego.speed_mps =
                if a == b { 0.0 } else { out_frames[a].ego.position.distance(out_frames[b].ego.position) / dt };
        }
        visit(Scene {
            id: format!("{DATASET}:{host}:{s}"),
            origin: SceneOrigin::Log { dataset: DATASET.into(), file: file.clone() },
            dt_s: dt,
            ego_extent: Extent::L5KIT_EGO,
            ego_track_id: None,
            map: map.clone(),
            frames: out_frames,
            columns: Default::default(),
            route: Default::default(),
            paths: Default::default(),
        })?;
    }
    Ok(scenes.len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_follow_the_most_likely_road_user_label() {
        let mut p = [0f32; 17];
        p[14] = 0.9;
        assert_eq!(kind_from_probabilities(&p), AgentKind::Pedestrian);
        p = [0.0; 17];
        p[3] = 0.3;
        p[7] = 0.25;
        assert_eq!(kind_from_probabilities(&p), AgentKind::Car, "0.55 > 0.5 and CAR is the most likely");
        p = [0.0; 17];
        p[1] = 0.6;
        p[6] = 0.4;
        assert_eq!(kind_from_probabilities(&p), AgentKind::Other, "road users sum to 0.4 only");
    }
}
