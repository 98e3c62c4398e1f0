//! Argoverse 2 motion forecasting: one folder per scenario holding `scenario_{id}.parquet` (one
//! row per track and timestep) and `log_map_archive_{id}.json` (the local vector map). A source
//! path is one such folder or a folder of them (a split such as `val/`), read one scenario at a time.
//!
//! Conversion into the scene model:
//! - a scene per scenario folder, id `argoverse2:{scenario_id}`; frames are timesteps 0 …
//!   `num_timestamps` − 1 at `dt_s` = (`end_timestamp` − `start_timestamp`) / (n − 1) (ns in
//!   the file; 0.1 s where those columns are absent);
//! - the ego is `track_id == "AV"`; the scene spans its first to last timestep and a missing step
//!   between them is interpolated ([`EgoState::fill_gaps`]); its speed is the velocity along
//!   its heading;
//! - agents: every other row at that timestep, in file order, with `position_x/y`, `heading`,
//!   `velocity_x/y`. Track ids are numbers in the dataset; a track id that is not (the `AV`, for
//!   one) gets `2⁴⁰ + rank` among such ids, sorted;
//! - box sizes are not recorded, so each type gets the size of [`extent_of`]; kinds: vehicle →
//!   car, bus, pedestrian, cyclist; motorcyclist, riderless bicycle, static, background,
//!   construction, unknown → other;
//! - the map ([`read_map`]); Argoverse 2 records no traffic lights, so frames have none.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use polars::prelude::*;
use serde::Deserialize;

use crate::geometry::{resample, Point};
use crate::map::{Crosswalk, Lane, LaneId, Map, MapData, TrafficControl};
use crate::model::{AgentKind, AgentState, EgoState, Extent, Frame, Scene, SceneOrigin};
use crate::SceneError;

/// Dataset name in scene origins.
pub const DATASET: &str = "argoverse2";
/// The ego's `track_id`.
pub const EGO_TRACK: &str = "AV";
/// First id given to track ids that are not numbers.
const TEXT_TRACK_BASE: u64 = 1 << 40;
/// Points of a centerline computed from the boundaries when the map does not store one.
const CENTERLINE_POINTS: usize = 10;

/// The box of an object type, since Argoverse 2 records none: typical dimensions of each type
/// (length, width in m). The ego (a Ford Fusion) is taken as a vehicle.
pub fn extent_of(object_type: &str) -> Extent {
    let (l, w) = match object_type {
        "vehicle" => (4.7, 1.9),
        "bus" => (12.0, 2.55),
        "pedestrian" => (0.6, 0.6),
        "cyclist" | "riderless_bicycle" => (1.8, 0.7),
        "motorcyclist" => (2.2, 0.9),
        _ => (1.0, 1.0),
    };
    Extent { length_m: l, width_m: w }
}

fn kind_of(object_type: &str) -> AgentKind {
    match object_type {
        "vehicle" => AgentKind::Car,
        "bus" => AgentKind::Bus,
        "pedestrian" => AgentKind::Pedestrian,
        "cyclist" => AgentKind::Cyclist,
        _ => AgentKind::Other,
    }
}

fn corrupt(path: &Path, what: impl Into<String>) -> SceneError {
    SceneError::Corrupt { path: path.to_path_buf(), what: what.into() }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SceneError + '_ {
    move |source| SceneError::Io { path: path.to_path_buf(), source }
}

/// The files of one scenario folder: its parquet and its map JSON.
fn scenario_files(dir: &Path) -> Option<(PathBuf, PathBuf)> {
    let mut parquet = None;
    let mut map = None;
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.starts_with("scenario_") && name.ends_with(".parquet") {
            parquet = Some(e.path());
        } else if name.starts_with("log_map_archive_") && name.ends_with(".json") {
            map = Some(e.path());
        }
    }
    Some((parquet?, map?))
}

/// The scenario folders of a source path, in name order: the path itself when it is one, else
/// the scenario folders directly inside it.
pub fn scenario_dirs(path: &Path) -> Result<Vec<PathBuf>, SceneError> {
    if scenario_files(path).is_some() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(io(path))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir() && scenario_files(p).is_some())
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(corrupt(path, "no Argoverse 2 scenario here: expected scenario_*.parquet and log_map_archive_*.json in this folder or its sub-folders"));
    }
    Ok(dirs)
}

/// Number of scenarios under `path`.
pub fn count_scenes(path: &Path) -> Result<usize, SceneError> {
    Ok(scenario_dirs(path)?.len())
}

/// Reads every scenario under `path`, handing each scene to `visit` in folder-name order.
pub fn read_scenes(path: &Path, mut visit: impl FnMut(Scene) -> Result<(), SceneError>) -> Result<usize, SceneError> {
    let dirs = scenario_dirs(path)?;
    for dir in &dirs {
        let (parquet, map) = scenario_files(dir).expect("listed folders hold both files");
        visit(read_scenario(&parquet, &map)?)?;
    }
    Ok(dirs.len())
}

#[derive(Deserialize)]
struct Xyz {
    x: f64,
    y: f64,
}

#[derive(Deserialize)]
struct LaneJson {
    id: i64,
    #[serde(default)]
    is_intersection: bool,
    left_lane_boundary: Vec<Xyz>,
    right_lane_boundary: Vec<Xyz>,
    #[serde(default)]
    centerline: Option<Vec<Xyz>>,
    #[serde(default)]
    predecessors: Vec<i64>,
    #[serde(default)]
    successors: Vec<i64>,
    #[serde(default)]
    left_neighbor_id: Option<i64>,
    #[serde(default)]
    right_neighbor_id: Option<i64>,
}

#[derive(Deserialize)]
struct CrossingJson {
    edge1: Vec<Xyz>,
    edge2: Vec<Xyz>,
}

#[derive(Deserialize)]
struct MapJson {
    lane_segments: BTreeMap<String, LaneJson>,
    #[serde(default)]
    pedestrian_crossings: BTreeMap<String, CrossingJson>,
    #[serde(default)]
    drivable_areas: BTreeMap<String, AreaJson>,
}

#[derive(Deserialize)]
struct AreaJson {
    area_boundary: Vec<Xyz>,
}

fn points(v: &[Xyz]) -> Vec<Point> {
    v.iter().map(|p| Point::new(p.x, p.y)).collect()
}

/// Mean direction of a polyline (end minus start).
fn direction(line: &[Point]) -> Point {
    match (line.first(), line.last()) {
        (Some(a), Some(b)) => *b - *a,
        _ => Point::default(),
    }
}

/// Reads a scenario's map JSON into map data.
///
/// Lanes are the `lane_segments` in id order, `source_id` the segment id; the centerline is the
/// stored one or, where absent, the mean of the two boundaries resampled to the same number of
/// points; successors and predecessors as listed (ids outside the local map dropped); a
/// neighbour counts only where it runs the same way (Argoverse 2 also lists the lane across the
/// centre line); `in_junction` is `is_intersection`; no traffic control or speed limit is
/// recorded. Crosswalks are the `pedestrian_crossings`, the polygon `edge1` then `edge2` reversed.
/// Drivable areas are the `drivable_areas`' `area_boundary` polygons, in id order.
pub fn read_map(path: &Path) -> Result<MapData, SceneError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    let json: MapJson =
        serde_json::from_str(&text).map_err(|e| corrupt(path, format!("not an Argoverse 2 map: {e}")))?;
    let mut segments: Vec<&LaneJson> = json.lane_segments.values().collect();
    segments.sort_by_key(|l| l.id);
    let index: HashMap<i64, LaneId> = segments.iter().enumerate().map(|(i, l)| (l.id, LaneId(i as u32))).collect();
    let mut centerlines = Vec::with_capacity(segments.len());
    for l in &segments {
        let (left, right) = (points(&l.left_lane_boundary), points(&l.right_lane_boundary));
        let centre = match &l.centerline {
            Some(c) if !c.is_empty() => points(c),
            _ => {
                let n = left.len().max(right.len()).max(CENTERLINE_POINTS);
                resample(&left, n).iter().zip(resample(&right, n)).map(|(a, b)| (*a + b) * 0.5).collect()
            }
        };
        if let Some(bad) = centre.iter().chain(&left).chain(&right).find(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(corrupt(path, format!("lane segment {}: non-finite point {bad:?}", l.id)));
        }
        if centre.is_empty() {
            return Err(corrupt(path, format!("lane segment {}: no centerline and no boundaries", l.id)));
        }
        centerlines.push(centre);
    }
    let same_way = |a: usize, b: LaneId| direction(&centerlines[a]).dot(direction(&centerlines[b.0 as usize])) > 0.0;
    let lanes = segments
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let ids = |v: &[i64]| v.iter().filter_map(|x| index.get(x).copied()).collect::<Vec<_>>();
            let neighbour = |n: Option<i64>| {
                n.and_then(|x| index.get(&x).copied()).filter(|b| same_way(i, *b)).into_iter().collect::<Vec<_>>()
            };
            Lane {
                id: LaneId(i as u32),
                source_id: l.id.to_string(),
                centerline: centerlines[i].clone(),
                left_boundary: points(&l.left_lane_boundary),
                right_boundary: points(&l.right_lane_boundary),
                successors: ids(&l.successors),
                predecessors: ids(&l.predecessors),
                left_neighbours: neighbour(l.left_neighbor_id),
                right_neighbours: neighbour(l.right_neighbor_id),
                traffic_control: TrafficControl::None,
                in_junction: l.is_intersection,
                speed_limit_mps: None,
            }
        })
        .collect();
    let mut crosswalks = Vec::new();
    for (id, c) in &json.pedestrian_crossings {
        let mut polygon = points(&c.edge1);
        polygon.extend(points(&c.edge2).into_iter().rev());
        if let Some(bad) = polygon.iter().find(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(corrupt(path, format!("pedestrian crossing {id}: non-finite point {bad:?}")));
        }
        if polygon.len() >= 3 {
            crosswalks.push(Crosswalk { polygon });
        }
    }
    let mut drivable_areas = Vec::new();
    for (id, a) in &json.drivable_areas {
        let polygon = points(&a.area_boundary);
        if let Some(bad) = polygon.iter().find(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(corrupt(path, format!("drivable area {id}: non-finite point {bad:?}")));
        }
        if polygon.len() >= 3 {
            drivable_areas.push(polygon);
        }
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    Ok(MapData {
        id: format!("{DATASET}:{stem}"),
        lanes,
        crosswalks,
        stop_lines: vec![],
        drivable_areas,
        road_edges: vec![],
    })
}

/// One typed column of the scenario table, with errors naming the file and the column.
struct Columns<'a> {
    df: &'a DataFrame,
    path: &'a Path,
}

impl<'a> Columns<'a> {
    fn get(&self, name: &str, want: &DataType) -> Result<&'a Column, SceneError> {
        let c = self.df.column(name).map_err(|_| corrupt(self.path, format!("missing column `{name}`")))?;
        if c.dtype() != want {
            return Err(corrupt(self.path, format!("column `{name}`: expected {want}, found {}", c.dtype())));
        }
        if c.null_count() > 0 {
            let row = (0..c.len()).find(|i| c.get(*i).is_ok_and(|v| v.is_null())).unwrap_or(0);
            return Err(corrupt(self.path, format!("column `{name}`, row {row}: null")));
        }
        Ok(c)
    }
    fn f64(&self, name: &str) -> Result<Vec<f64>, SceneError> {
        let c = self.get(name, &DataType::Float64)?;
        let v: Vec<f64> = c.f64().expect("checked dtype").into_no_null_iter().collect();
        if let Some(row) = v.iter().position(|x| !x.is_finite()) {
            return Err(corrupt(self.path, format!("column `{name}`, row {row}: non-finite value {}", v[row])));
        }
        Ok(v)
    }
    fn i64(&self, name: &str) -> Result<Vec<i64>, SceneError> {
        Ok(self.get(name, &DataType::Int64)?.i64().expect("checked dtype").into_no_null_iter().collect())
    }
    fn str(&self, name: &str) -> Result<Vec<String>, SceneError> {
        let ca = self.get(name, &DataType::String)?.str().expect("checked dtype");
        Ok((0..ca.len()).map(|i| ca.get(i).unwrap_or_default().to_string()).collect())
    }
    fn has(&self, name: &str) -> bool {
        self.df.column(name).is_ok()
    }
}

/// Reads one scenario: its parquet table and its map JSON.
pub fn read_scenario(parquet: &Path, map_json: &Path) -> Result<Scene, SceneError> {
    let map = Arc::new(Map::new(read_map(map_json)?));
    let file = std::fs::File::open(parquet).map_err(io(parquet))?;
    let df = crate::parquet::read(file, None).map_err(|e| corrupt(parquet, e.to_string()))?;
    let cols = Columns { df: &df, path: parquet };
    let track = cols.str("track_id")?;
    let object_type = cols.str("object_type")?;
    let timestep = cols.i64("timestep")?;
    let (px, py) = (cols.f64("position_x")?, cols.f64("position_y")?);
    let heading = cols.f64("heading")?;
    let (vx, vy) = (cols.f64("velocity_x")?, cols.f64("velocity_y")?);
    let scenario_id = if cols.has("scenario_id") { cols.str("scenario_id")?.into_iter().next() } else { None };
    let rows = track.len();
    let max_step = timestep.iter().copied().max().unwrap_or(-1);
    let steps = if cols.has("num_timestamps") {
        cols.i64("num_timestamps")?.first().copied().unwrap_or(0)
    } else {
        max_step + 1
    };
    if let Some(row) = timestep.iter().position(|t| *t < 0 || *t >= steps) {
        return Err(corrupt(parquet, format!("row {row}: timestep {} outside 0..{steps}", timestep[row])));
    }
    let dt_s = if cols.has("start_timestamp") && cols.has("end_timestamp") && steps > 1 {
        let (a, b) = (cols.f64("start_timestamp")?, cols.f64("end_timestamp")?);
        match (a.first(), b.first()) {
            (Some(a), Some(b)) if b > a => (b - a) * 1e-9 / (steps - 1) as f64,
            _ => 0.1,
        }
    } else {
        0.1
    };
    // Track ids: numbers as they are, other ids (the AV) after 2⁴⁰ by sorted rank.
    let text_ids: BTreeSet<&str> = track.iter().map(String::as_str).filter(|t| t.parse::<u64>().is_err()).collect();
    let text_rank: HashMap<&str, u64> =
        text_ids.iter().enumerate().map(|(i, t)| (*t, TEXT_TRACK_BASE + i as u64)).collect();
    let id_of = |t: &str| t.parse::<u64>().unwrap_or_else(|_| text_rank[t]);

    let n = steps as usize;
    let mut ego: Vec<Option<EgoState>> = vec![None; n];
    let mut agents: Vec<Vec<AgentState>> = vec![Vec::new(); n];
    let mut seen = std::collections::HashSet::with_capacity(rows);
    for r in 0..rows {
        let k = timestep[r] as usize;
        if !seen.insert((track[r].as_str(), k)) {
            return Err(corrupt(parquet, format!("row {r}: track {} appears twice at timestep {k}", track[r])));
        }
        let position = Point::new(px[r], py[r]);
        let v = Point::new(vx[r], vy[r]);
        if track[r] == EGO_TRACK {
            ego[k] =
                Some(EgoState { position, yaw_rad: heading[r], speed_mps: v.dot(Point::from_heading(heading[r])) });
        } else {
            agents[k].push(AgentState {
                track_id: id_of(&track[r]),
                kind: kind_of(&object_type[r]),
                centroid: position,
                yaw_rad: heading[r],
                extent: extent_of(&object_type[r]),
                velocity_mps: v,
            });
        }
    }
    let first =
        ego.iter().position(Option::is_some).ok_or_else(|| corrupt(parquet, "no row of the ego (track_id AV)"))?;
    let last = ego.iter().rposition(Option::is_some).expect("one exists");
    let egos = EgoState::fill_gaps(&ego[first..=last]).expect("the ends are recorded");
    let frames = egos
        .into_iter()
        .zip(agents.drain(first..=last))
        .enumerate()
        .map(|(i, (ego, agents))| Frame { timestamp_s: i as f64 * dt_s, ego, agents, traffic_lights: vec![] })
        .collect();
    let folder = parquet.parent().and_then(|p| p.file_name()).map(|s| s.to_string_lossy().to_string());
    let id = scenario_id.or(folder).unwrap_or_default();
    Ok(Scene {
        id: format!("{DATASET}:{id}"),
        origin: SceneOrigin::Log { dataset: DATASET.into(), file: parquet.display().to_string() },
        dt_s,
        ego_extent: extent_of("vehicle"),
        ego_track_id: Some(id_of(EGO_TRACK)),
        map,
        frames,
        columns: Default::default(),
        route: Default::default(),
        paths: Default::default(),
    })
}
