//! Waymo Open Motion: TFRecord files ([`tfrecord`]) of `Scenario` protobuf messages ([`proto`]),
//! read one record at a time so memory holds one scenario, whatever the file's size.
//!
//! Conversion into the scene model:
//! - a scene per record; `dt_s` is the mean step of `timestamps_seconds` and `timestamp_s` counts
//!   from the scene's first frame;
//! - the ego is `tracks[sdc_track_index]`. The scene spans the ego's first to last valid state;
//!   an invalid ego state between them is interpolated linearly from its valid neighbours (the
//!   scene model has an ego at every frame). The ego box is the SDC's own recorded length and
//!   width (its first valid state); its speed is the velocity along its heading;
//! - agents: every other track with a valid state at that step, in track order; an invalid state
//!   is an absent agent. `track_id` is the track's `id`; the box, heading and velocity are the
//!   state's. Kinds: vehicle → `car` (Waymo does not tell buses and trucks apart), pedestrian,
//!   cyclist, other and unset → `other`;
//! - traffic lights: `dynamic_map_states[step].lane_states` give each controlled lane's state:
//!   stop, arrow stop and flashing stop → red; caution (all three) → yellow; go and arrow go →
//!   green; unknown → unknown. Lanes the map does not hold are dropped;
//! - the map ([`convert_map`]): one map per scenario, id `waymo-motion:{scenario_id}`.

pub mod proto;
pub mod tfrecord;

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use prost::Message;

use crate::geometry::{point_segment_distance, Point};
use crate::map::{Crosswalk, Lane, LaneId, Map, MapData, StopLine, TrafficControl};
use crate::model::{AgentKind, AgentState, EgoState, Extent, Frame, LaneLight, LightState, Scene, SceneOrigin};
use crate::SceneError;

use proto::{FeatureData, MapPoint, Scenario};
use tfrecord::Records;

/// Dataset name in scene origins.
pub const DATASET: &str = "waymo-motion";
/// Half the width of a lane without a recorded boundary (junction connectors), m.
pub const DEFAULT_HALF_LANE_WIDTH_M: f64 = 1.8;
/// Half the length of a stop line drawn across a lane at its stop point, m.
const STOP_LINE_HALF_M: f64 = 1.8;
/// Miles per hour in m/s.
const MPH: f64 = 0.447_04;

fn corrupt(path: &Path, what: impl Into<String>) -> SceneError {
    SceneError::Corrupt { path: path.to_path_buf(), what: what.into() }
}

fn from_framing((path, what): (PathBuf, String)) -> SceneError {
    SceneError::Corrupt { path, what }
}

fn open(path: &Path) -> Result<Records, SceneError> {
    Records::open(path).map_err(|source| SceneError::Io { path: path.to_path_buf(), source })
}

/// The TFRecord files of a source path: the file itself, or the files of a folder whose name
/// holds `tfrecord` (as in `training.tfrecord-00000-of-01000`), in name order.
pub fn files(path: &Path) -> Result<Vec<PathBuf>, SceneError> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|source| SceneError::Io { path: path.to_path_buf(), source })?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file() && p.file_name().is_some_and(|n| n.to_string_lossy().contains("tfrecord")))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(corrupt(path, "no TFRecord file (a name holding `tfrecord`) in this folder"));
    }
    Ok(files)
}

/// Number of scenarios (records) under `path`; checks each record's header only.
pub fn count_scenes(path: &Path) -> Result<usize, SceneError> {
    let mut n = 0;
    for file in files(path)? {
        let mut records = open(&file)?;
        while records.skip_record().map_err(from_framing)? {}
        n += records.index();
    }
    Ok(n)
}

/// Reads every scenario under `path` (a TFRecord file or a folder of them, see [`files`]),
/// handing each scene to `visit` in order. Returns the number of scenes.
pub fn read_scenes(path: &Path, mut visit: impl FnMut(Scene) -> Result<(), SceneError>) -> Result<usize, SceneError> {
    let mut n = 0;
    for file in files(path)? {
        n += read_file(&file, &mut visit)?;
    }
    Ok(n)
}

/// Reads the scenarios of one TFRecord file.
fn read_file(path: &Path, visit: &mut impl FnMut(Scene) -> Result<(), SceneError>) -> Result<usize, SceneError> {
    let mut records = open(path)?;
    let mut n = 0;
    loop {
        let index = records.index();
        let Some(bytes) = records.next_record().map_err(from_framing)? else { break };
        let scenario = Scenario::decode(bytes.as_slice())
            .map_err(|e| corrupt(path, format!("record {index}: not a Scenario protobuf: {e}")))?;
        drop(bytes);
        let scene = convert(&scenario, &path.display().to_string())
            .map_err(|what| corrupt(path, format!("record {index}: {what}")))?;
        visit(scene)?;
        n += 1;
    }
    Ok(n)
}

fn xy(p: &MapPoint) -> Point {
    Point::new(p.x.unwrap_or(0.0), p.y.unwrap_or(0.0))
}

fn finite(p: Point) -> bool {
    p.x.is_finite() && p.y.is_finite()
}

fn light_state(code: i32) -> LightState {
    match code {
        1 | 4 | 7 => LightState::Red,
        2 | 5 | 8 => LightState::Yellow,
        3 | 6 => LightState::Green,
        _ => LightState::Unknown,
    }
}

fn kind_of(object_type: i32) -> AgentKind {
    match object_type {
        1 => AgentKind::Car,
        2 => AgentKind::Pedestrian,
        3 => AgentKind::Cyclist,
        _ => AgentKind::Other,
    }
}

/// Converts one decoded scenario; `file` goes into the scene's origin. Errors say what is wrong
/// and where inside the scenario (track, step, feature).
pub(crate) fn convert(s: &Scenario, file: &str) -> Result<Scene, String> {
    let steps = s.timestamps_seconds.len();
    if steps == 0 {
        return Err("no timestamps_seconds".into());
    }
    if let Some(w) =
        s.timestamps_seconds.windows(2).position(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
    {
        return Err(format!("timestamps_seconds do not increase at step {}", w + 1));
    }
    for (i, t) in s.tracks.iter().enumerate() {
        if t.states.len() != steps {
            return Err(format!("track {i} has {} states, expected one per step ({steps})", t.states.len()));
        }
        if t.id.is_some_and(|id| id < 0) {
            return Err(format!("track {i} has negative id {}", t.id.unwrap_or_default()));
        }
    }
    if s.dynamic_map_states.len() > steps {
        return Err(format!("{} dynamic_map_states for {steps} steps", s.dynamic_map_states.len()));
    }
    let sdc = s.sdc_track_index.ok_or("no sdc_track_index")?;
    let ego_track = usize::try_from(sdc)
        .ok()
        .and_then(|i| s.tracks.get(i))
        .ok_or_else(|| format!("sdc_track_index {sdc} outside the {} tracks", s.tracks.len()))?;
    let valid = |st: &proto::ObjectState| st.valid.unwrap_or(false);
    let first = ego_track.states.iter().position(valid).ok_or("the ego track has no valid state")?;
    let last = ego_track.states.iter().rposition(valid).expect("a valid state exists");

    let scenario_id = s.scenario_id.clone().unwrap_or_default();
    let (map_data, lane_of_feature) = convert_map(s, &format!("{DATASET}:{scenario_id}"))?;
    let map = Arc::new(Map::new(map_data));

    let ego_state = |k: usize| -> Result<EgoState, String> {
        let st = &ego_track.states[k];
        let position = Point::new(st.center_x.unwrap_or(0.0), st.center_y.unwrap_or(0.0));
        let yaw = st.heading.unwrap_or(0.0) as f64;
        let v = Point::new(st.velocity_x.unwrap_or(0.0) as f64, st.velocity_y.unwrap_or(0.0) as f64);
        if !(finite(position) && yaw.is_finite() && finite(v)) {
            return Err(format!("ego track {sdc}, step {k}: non-finite state {position:?}, yaw {yaw}, velocity {v:?}"));
        }
        Ok(EgoState { position, yaw_rad: yaw, speed_mps: v.dot(Point::from_heading(yaw)) })
    };
    let first_state = &ego_track.states[first];
    let ego_extent = Extent {
        length_m: first_state.length.unwrap_or(Extent::L5KIT_EGO.length_m as f32) as f64,
        width_m: first_state.width.unwrap_or(Extent::L5KIT_EGO.width_m as f32) as f64,
    };
    if !(ego_extent.length_m.is_finite() && ego_extent.width_m.is_finite()) {
        return Err(format!("ego track {sdc}: non-finite box {ego_extent:?}"));
    }

    let recorded = (first..=last)
        .map(|k| if valid(&ego_track.states[k]) { ego_state(k).map(Some) } else { Ok(None) })
        .collect::<Result<Vec<_>, _>>()?;
    let egos = EgoState::fill_gaps(&recorded).expect("the first and last ego states are valid");
    let mut frames = Vec::with_capacity(egos.len());
    for (k, ego) in (first..=last).zip(egos) {
        let mut agents = Vec::new();
        for (i, t) in s.tracks.iter().enumerate() {
            let st = &t.states[k];
            if i == sdc as usize || !valid(st) {
                continue;
            }
            let centroid = Point::new(st.center_x.unwrap_or(0.0), st.center_y.unwrap_or(0.0));
            let yaw = st.heading.unwrap_or(0.0) as f64;
            let extent = Extent { length_m: st.length.unwrap_or(0.0) as f64, width_m: st.width.unwrap_or(0.0) as f64 };
            let v = Point::new(st.velocity_x.unwrap_or(0.0) as f64, st.velocity_y.unwrap_or(0.0) as f64);
            if !(finite(centroid)
                && yaw.is_finite()
                && finite(v)
                && extent.length_m.is_finite()
                && extent.width_m.is_finite())
            {
                return Err(format!("track {i}, step {k}: non-finite state {centroid:?}, yaw {yaw}, velocity {v:?}"));
            }
            agents.push(AgentState {
                track_id: t.id.unwrap_or(i as i32) as u64,
                kind: kind_of(t.object_type.unwrap_or(0)),
                centroid,
                yaw_rad: yaw,
                extent,
                velocity_mps: v,
            });
        }
        let traffic_lights = s
            .dynamic_map_states
            .get(k)
            .map(|d| {
                d.lane_states
                    .iter()
                    .filter_map(|l| {
                        let lane = *lane_of_feature.get(&l.lane?)?;
                        Some(LaneLight { lane, state: light_state(l.state.unwrap_or(0)) })
                    })
                    .collect()
            })
            .unwrap_or_default();
        frames.push(Frame {
            timestamp_s: s.timestamps_seconds[k] - s.timestamps_seconds[first],
            ego,
            agents,
            traffic_lights,
        });
    }
    let dt_s = if last > first {
        (s.timestamps_seconds[last] - s.timestamps_seconds[first]) / (last - first) as f64
    } else {
        0.1
    };
    Ok(Scene {
        id: format!("{DATASET}:{scenario_id}"),
        origin: SceneOrigin::Log { dataset: DATASET.into(), file: file.to_string() },
        dt_s,
        ego_extent,
        ego_track_id: Some(ego_track.id.unwrap_or(sdc) as u64),
        map,
        frames,
        columns: Default::default(),
        route: Default::default(),
        paths: Default::default(),
    })
}

/// The point of `line` nearest to `p`.
fn nearest_on(line: &[Point], p: Point) -> Option<Point> {
    match line {
        [] => None,
        [only] => Some(*only),
        _ => line
            .windows(2)
            .map(|w| {
                let (d, t) = point_segment_distance(p, w[0], w[1]);
                (d, w[0] + (w[1] - w[0]) * t)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, q)| q),
    }
}

/// Direction of travel at point `i` of a polyline.
fn tangent(line: &[Point], i: usize) -> Point {
    let (a, b) = if line.len() < 2 {
        return Point::new(1.0, 0.0);
    } else if i + 1 < line.len() {
        (line[i], line[i + 1])
    } else {
        (line[i - 1], line[i])
    };
    let d = b - a;
    let n = d.norm();
    if n > 0.0 {
        d * (1.0 / n)
    } else {
        Point::new(1.0, 0.0)
    }
}

/// A lane boundary with one point per centerline point: where a boundary segment covers the point,
/// the nearest point of that road line or edge; elsewhere the centerline offset by
/// [`DEFAULT_HALF_LANE_WIDTH_M`] to that side (`side` +1 left, −1 right).
fn boundary(
    centerline: &[Point],
    segments: &[proto::BoundarySegment],
    lines: &HashMap<i64, Vec<Point>>,
    side: f64,
) -> Vec<Point> {
    centerline
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let covered = segments.iter().find(|b| {
                let (s, e) = (b.lane_start_index.unwrap_or(0) as i64, b.lane_end_index.unwrap_or(0) as i64);
                (s..=e).contains(&(i as i64))
            });
            covered
                .and_then(|b| lines.get(&b.boundary_feature_id?))
                .and_then(|line| nearest_on(line, *c))
                .unwrap_or_else(|| *c + tangent(centerline, i).perp_left() * (side * DEFAULT_HALF_LANE_WIDTH_M))
        })
        .collect()
}

/// A short line across `lane` at its point nearest `at`.
fn stop_line_across(lane: &Lane, at: Point, lane_id: LaneId) -> StopLine {
    let i = (0..lane.centerline.len())
        .min_by(|a, b| lane.centerline[*a].distance(at).total_cmp(&lane.centerline[*b].distance(at)))
        .unwrap_or(0);
    let c = lane.centerline.get(i).copied().unwrap_or(at);
    let across = tangent(&lane.centerline, i).perp_left() * STOP_LINE_HALF_M;
    StopLine { line: vec![c + across, c - across], lanes: vec![lane_id] }
}

/// The scenario's map features as a scene map, and the lane of each lane feature id.
///
/// - lanes: every `lane` feature in file order, `source_id` its feature id; centerline its
///   polyline; boundaries from its boundary segments (see [`boundary`]); successors `exit_lanes`,
///   predecessors `entry_lanes`, neighbours `left_neighbors` / `right_neighbors` (ids not in the
///   map dropped); `in_junction` when the lane is `interpolating` or has no boundary on either
///   side (Waymo's junction connectors); the speed limit converted from mph;
/// - traffic control: `signal` for lanes that any step's signal states name, else `stop` for
///   lanes a stop sign controls;
/// - road edges: every `road_edge` polyline (boundaries and medians), oriented as Waymo draws
///   them, with the road on their left;
/// - crosswalks: the `crosswalk` polygons; stop lines: across each stop-sign lane at the point
///   nearest the sign, and across each signalled lane at its first recorded stop point.
pub(crate) fn convert_map(s: &Scenario, id: &str) -> Result<(MapData, HashMap<i64, LaneId>), String> {
    let mut lines: HashMap<i64, Vec<Point>> = HashMap::new();
    let mut lane_of_feature: HashMap<i64, LaneId> = HashMap::new();
    for (k, f) in s.map_features.iter().enumerate() {
        let fid = f.id.unwrap_or(-1);
        let pts: Vec<&MapPoint> = match &f.data {
            Some(FeatureData::Lane(l)) => l.polyline.iter().collect(),
            Some(FeatureData::RoadLine(l) | FeatureData::RoadEdge(l)) => l.polyline.iter().collect(),
            Some(FeatureData::Crosswalk(c)) => c.polygon.iter().collect(),
            Some(FeatureData::StopSign(st)) => st.position.iter().collect(),
            None => vec![],
        };
        if let Some(bad) = pts.iter().map(|p| xy(p)).find(|p| !finite(*p)) {
            return Err(format!("map feature {k} (id {fid}): non-finite point {bad:?}"));
        }
        match &f.data {
            Some(FeatureData::RoadLine(l) | FeatureData::RoadEdge(l)) => {
                lines.insert(fid, l.polyline.iter().map(xy).collect());
            }
            Some(FeatureData::Lane(l)) => {
                if l.polyline.is_empty() {
                    return Err(format!("map feature {k} (lane {fid}): empty polyline"));
                }
                let next = LaneId(lane_of_feature.len() as u32);
                if lane_of_feature.insert(fid, next).is_some() {
                    return Err(format!("map feature {k}: lane id {fid} appears twice"));
                }
            }
            _ => {}
        }
    }
    let signalled: HashSet<i64> =
        s.dynamic_map_states.iter().flat_map(|d| d.lane_states.iter().filter_map(|l| l.lane)).collect();
    let stop_signed: HashSet<i64> = s
        .map_features
        .iter()
        .filter_map(|f| match &f.data {
            Some(FeatureData::StopSign(st)) => Some(st.lane.iter().copied()),
            _ => None,
        })
        .flatten()
        .collect();
    let ids = |v: &[i64]| -> Vec<LaneId> { v.iter().filter_map(|i| lane_of_feature.get(i).copied()).collect() };
    let neighbours = |v: &[proto::LaneNeighbor]| -> Vec<LaneId> {
        v.iter().filter_map(|n| lane_of_feature.get(&n.feature_id?).copied()).collect()
    };
    let mut lanes = Vec::with_capacity(lane_of_feature.len());
    let (mut crosswalks, mut stop_signs, mut road_edges) = (Vec::new(), Vec::new(), Vec::new());
    for f in &s.map_features {
        let fid = f.id.unwrap_or(-1);
        match &f.data {
            Some(FeatureData::Lane(l)) => {
                let centerline: Vec<Point> = l.polyline.iter().map(xy).collect();
                let traffic_control = if signalled.contains(&fid) {
                    TrafficControl::Signal
                } else if stop_signed.contains(&fid) {
                    TrafficControl::Stop
                } else {
                    TrafficControl::None
                };
                lanes.push(Lane {
                    id: LaneId(lanes.len() as u32),
                    source_id: fid.to_string(),
                    left_boundary: boundary(&centerline, &l.left_boundaries, &lines, 1.0),
                    right_boundary: boundary(&centerline, &l.right_boundaries, &lines, -1.0),
                    centerline,
                    successors: ids(&l.exit_lanes),
                    predecessors: ids(&l.entry_lanes),
                    left_neighbours: neighbours(&l.left_neighbors),
                    right_neighbours: neighbours(&l.right_neighbors),
                    traffic_control,
                    in_junction: l.interpolating.unwrap_or(false)
                        || (l.left_boundaries.is_empty() && l.right_boundaries.is_empty()),
                    speed_limit_mps: l.speed_limit_mph.filter(|v| *v > 0.0 && v.is_finite()).map(|v| v * MPH),
                });
            }
            Some(FeatureData::Crosswalk(c)) if c.polygon.len() >= 3 => {
                crosswalks.push(Crosswalk { polygon: c.polygon.iter().map(xy).collect() });
            }
            Some(FeatureData::StopSign(st)) => stop_signs.push(st),
            Some(FeatureData::RoadEdge(e)) if e.polyline.len() >= 2 => {
                road_edges.push(e.polyline.iter().map(xy).collect())
            }
            _ => {}
        }
    }
    let mut stop_lines = Vec::new();
    for st in stop_signs {
        let Some(at) = st.position.as_ref().map(xy) else { continue };
        for lane in st.lane.iter().filter_map(|l| lane_of_feature.get(l)) {
            stop_lines.push(stop_line_across(&lanes[lane.0 as usize], at, *lane));
        }
    }
    let mut seen = HashSet::new();
    for ls in s.dynamic_map_states.iter().flat_map(|d| &d.lane_states) {
        let (Some(fid), Some(p)) = (ls.lane, ls.stop_point.as_ref()) else { continue };
        let at = xy(p);
        if !finite(at) {
            return Err(format!("signal state of lane {fid}: non-finite stop point {at:?}"));
        }
        if let Some(lane) = lane_of_feature.get(&fid) {
            if seen.insert(fid) {
                stop_lines.push(stop_line_across(&lanes[lane.0 as usize], at, *lane));
            }
        }
    }
    Ok((
        MapData { id: id.to_string(), lanes, crosswalks, stop_lines, drivable_areas: vec![], road_edges },
        lane_of_feature,
    ))
}

#[cfg(test)]
mod tests {
    use super::proto::*;
    use super::*;

    fn pt(x: f64, y: f64) -> MapPoint {
        MapPoint { x: Some(x), y: Some(y) }
    }

    fn state(x: f64, valid: bool) -> ObjectState {
        ObjectState {
            center_x: Some(x),
            center_y: Some(0.0),
            length: Some(4.5),
            width: Some(2.0),
            heading: Some(0.0),
            velocity_x: Some(10.0),
            velocity_y: Some(0.0),
            valid: Some(valid),
        }
    }

    /// A two-lane scenario built here: a signalled lane with a road line on its right, a stop-sign
    /// lane, a crosswalk, and three steps where the ego's middle state and one agent state are invalid.
    fn scenario() -> Scenario {
        let lane = |poly: Vec<MapPoint>, right: Vec<BoundarySegment>, exit: Vec<i64>| {
            Some(FeatureData::Lane(LaneCenter {
                polyline: poly,
                right_boundaries: right,
                exit_lanes: exit,
                ..Default::default()
            }))
        };
        Scenario {
            timestamps_seconds: vec![0.0, 0.1, 0.2],
            scenario_id: Some("abc".into()),
            sdc_track_index: Some(1),
            tracks: vec![
                Track {
                    id: Some(7),
                    object_type: Some(2),
                    states: vec![state(5.0, true), state(6.0, false), state(7.0, true)],
                },
                Track {
                    id: Some(3),
                    object_type: Some(1),
                    states: vec![state(0.0, true), state(0.0, false), state(2.0, true)],
                },
            ],
            dynamic_map_states: vec![
                DynamicMapState {
                    lane_states: vec![TrafficSignalLaneState {
                        lane: Some(100),
                        state: Some(4),
                        stop_point: Some(pt(10.0, 0.0)),
                    }],
                },
                DynamicMapState {
                    lane_states: vec![TrafficSignalLaneState { lane: Some(100), state: Some(6), stop_point: None }],
                },
                DynamicMapState {
                    lane_states: vec![TrafficSignalLaneState { lane: Some(999), state: Some(5), stop_point: None }],
                },
            ],
            map_features: vec![
                MapFeature {
                    id: Some(100),
                    data: lane(
                        vec![pt(0.0, 0.0), pt(5.0, 0.0), pt(10.0, 0.0)],
                        vec![BoundarySegment {
                            lane_start_index: Some(0),
                            lane_end_index: Some(1),
                            boundary_feature_id: Some(300),
                        }],
                        vec![200],
                    ),
                },
                MapFeature {
                    id: Some(300),
                    data: Some(FeatureData::RoadLine(Polyline {
                        kind: Some(1),
                        polyline: vec![pt(-5.0, -2.0), pt(20.0, -2.0)],
                    })),
                },
                MapFeature { id: Some(200), data: lane(vec![pt(10.0, 0.0), pt(20.0, 0.0)], vec![], vec![]) },
                MapFeature {
                    id: Some(400),
                    data: Some(FeatureData::StopSign(StopSign { lane: vec![200], position: Some(pt(19.0, -3.0)) })),
                },
                MapFeature {
                    id: Some(500),
                    data: Some(FeatureData::Crosswalk(Polygon {
                        polygon: vec![pt(12.0, -3.0), pt(14.0, -3.0), pt(14.0, 3.0), pt(12.0, 3.0)],
                    })),
                },
            ],
            current_time_index: Some(1),
        }
    }

    #[test]
    fn a_scenario_encoded_here_converts_as_documented() {
        let bytes = scenario().encode_to_vec();
        let s = convert(&Scenario::decode(bytes.as_slice()).unwrap(), "t").unwrap();
        assert_eq!(s.id, "waymo-motion:abc");
        assert_eq!(s.frames.len(), 3);
        assert!((s.dt_s - 0.1).abs() < 1e-12);
        assert_eq!(s.ego_extent, Extent { length_m: 4.5, width_m: 2.0 });
        // The invalid middle ego state is interpolated, not put at the origin.
        assert!((s.frames[1].ego.position.x - 1.0).abs() < 1e-12);
        assert!((s.frames[0].ego.speed_mps - 10.0).abs() < 1e-6);
        // The invalid agent state is an absent agent.
        assert_eq!(s.frames.iter().map(|f| f.agents.len()).collect::<Vec<_>>(), vec![1, 0, 1]);
        assert_eq!(s.frames[0].agents[0].track_id, 7);
        assert_eq!(s.frames[0].agents[0].kind, AgentKind::Pedestrian);
        let lanes = s.map.lanes();
        assert_eq!(lanes.len(), 2);
        assert_eq!(lanes[0].source_id, "100");
        assert_eq!(lanes[0].successors, vec![LaneId(1)]);
        assert_eq!(lanes[0].traffic_control, TrafficControl::Signal);
        assert_eq!(lanes[1].traffic_control, TrafficControl::Stop);
        assert!(lanes[1].in_junction && !lanes[0].in_junction);
        // Right boundary: the road line where covered (points 0 and 1), the default offset after.
        assert!((lanes[0].right_boundary[0].y + 2.0).abs() < 1e-12);
        assert!((lanes[0].right_boundary[2].y + DEFAULT_HALF_LANE_WIDTH_M).abs() < 1e-12);
        assert!((lanes[0].left_boundary[1].y - DEFAULT_HALF_LANE_WIDTH_M).abs() < 1e-12);
        assert_eq!(s.map.crosswalks().len(), 1);
        assert_eq!(s.map.stop_lines().len(), 2, "one for the stop sign, one at the signal's stop point");
        assert_eq!(s.frames[0].traffic_lights, vec![LaneLight { lane: LaneId(0), state: LightState::Red }]);
        assert_eq!(s.frames[1].traffic_lights, vec![LaneLight { lane: LaneId(0), state: LightState::Green }]);
        assert!(s.frames[2].traffic_lights.is_empty(), "lane 999 is not in the map");
    }

    #[test]
    fn inconsistent_scenarios_are_refused_with_the_place_named() {
        let mut s = scenario();
        s.tracks[0].states.pop();
        assert!(convert(&s, "t").unwrap_err().contains("track 0 has 2 states"));
        let mut s = scenario();
        s.sdc_track_index = Some(5);
        assert!(convert(&s, "t").unwrap_err().contains("sdc_track_index 5"));
        let mut s = scenario();
        s.tracks[0].states[2].center_x = Some(f64::NAN);
        assert!(convert(&s, "t").unwrap_err().contains("track 0, step 2: non-finite"));
        let mut s = scenario();
        s.timestamps_seconds[2] = 0.05;
        assert!(convert(&s, "t").unwrap_err().contains("do not increase"));
    }
}
