//! l5kit's semantic map (`semantic_map.pb`, protobuf package `l5kit.maps`) into the scene map.
//!
//! The messages below are written from the field numbers of the public `road_network.proto`
//! (only the fields bench reads; protobuf skips the others). Geometry is stored as cumulative
//! centimetre deltas in a local east-north-up frame at a `GeoFrame` origin; like l5kit, the
//! bearing and altitude are ignored (h₀ = 0). Points go ENU → ECEF (WGS84) → world with the
//! inverse of the dataset's `world_to_ecef` (from `meta.json`).
//!
//! Conversion: a lane's centerline is the mean of its two boundaries resampled to the same number
//! of points; `lanes_ahead` are successors (predecessors are derived), the adjacent lane-change
//! lanes are the neighbours; a lane whose parent is a junction is `in_junction`; its traffic
//! controls give `signal` (a traffic light), `stop` or `yield`. Crosswalks are the pedestrian
//! crosswalk elements with points; stop lines are the stop-line elements.

use std::collections::HashMap;
use std::path::Path;

use prost::Message;

use crate::geometry::Point;
use crate::map::{Crosswalk, Lane, LaneId, MapData, StopLine, TrafficControl};
use crate::model::{LaneLight, LightState};
use crate::SceneError;

/// `MapFragment`.
#[derive(Clone, PartialEq, Message)]
pub struct MapFragment {
    /// Fragment name.
    #[prost(string, tag = "1")]
    pub name: String,
    /// The elements.
    #[prost(message, repeated, tag = "2")]
    pub elements: Vec<MapElement>,
}

/// `MapElement`.
#[derive(Clone, PartialEq, Message)]
pub struct MapElement {
    /// Element id.
    #[prost(message, optional, tag = "1")]
    pub id: Option<GlobalId>,
    /// The element itself.
    #[prost(message, optional, tag = "2")]
    pub element: Option<Element>,
}

/// `GlobalId`: the id bytes, used as a UTF-8 key.
#[derive(Clone, PartialEq, Eq, Hash, Message)]
pub struct GlobalId {
    /// Id bytes.
    #[prost(bytes = "vec", tag = "1")]
    pub id: Vec<u8>,
}

/// `Element` (the kinds bench reads).
#[derive(Clone, PartialEq, Message)]
pub struct Element {
    /// Which kind.
    #[prost(oneof = "ElementKind", tags = "3, 4, 5")]
    pub kind: Option<ElementKind>,
}

/// The `oneof element` of `Element`.
#[allow(clippy::large_enum_variant)] // decoded once per element; boxing buys nothing here
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum ElementKind {
    /// A lane.
    #[prost(message, tag = "3")]
    Lane(LaneMsg),
    /// A traffic-control element.
    #[prost(message, tag = "4")]
    TrafficControlElement(TrafficControlElement),
    /// A junction.
    #[prost(message, tag = "5")]
    Junction(Junction),
}

/// `GeoLocation`.
#[derive(Clone, PartialEq, Message)]
pub struct GeoLocation {
    /// Latitude × 10⁷.
    #[prost(sfixed32, tag = "1")]
    pub lat_e7: i32,
    /// Longitude × 10⁷.
    #[prost(sfixed32, tag = "2")]
    pub lng_e7: i32,
}

/// `GeoFrame`.
#[derive(Clone, PartialEq, Message)]
pub struct GeoFrame {
    /// Origin of the local ENU frame.
    #[prost(message, optional, tag = "1")]
    pub origin: Option<GeoLocation>,
    /// Bearing (ignored, as l5kit does).
    #[prost(float, tag = "2")]
    pub bearing_degrees: f32,
}

/// `Lane.Boundary`.
#[derive(Clone, PartialEq, Message)]
pub struct Boundary {
    /// East deltas, cm.
    #[prost(sint32, repeated, tag = "1")]
    pub vertex_deltas_x_cm: Vec<i32>,
    /// North deltas, cm.
    #[prost(sint32, repeated, tag = "2")]
    pub vertex_deltas_y_cm: Vec<i32>,
    /// Up deltas, cm.
    #[prost(sint32, repeated, tag = "3")]
    pub vertex_deltas_z_cm: Vec<i32>,
}

/// `Lane`.
#[derive(Clone, PartialEq, Message)]
pub struct LaneMsg {
    /// Segment or junction the lane belongs to.
    #[prost(message, optional, tag = "1")]
    pub parent_segment_or_junction: Option<GlobalId>,
    /// Local frame of the boundaries.
    #[prost(message, optional, tag = "2")]
    pub geo_frame: Option<GeoFrame>,
    /// Left boundary.
    #[prost(message, optional, tag = "3")]
    pub left_boundary: Option<Boundary>,
    /// Right boundary.
    #[prost(message, optional, tag = "4")]
    pub right_boundary: Option<Boundary>,
    /// Lanes that continue this one.
    #[prost(message, repeated, tag = "5")]
    pub lanes_ahead: Vec<GlobalId>,
    /// Lane reached by a change to the left.
    #[prost(message, optional, tag = "6")]
    pub adjacent_lane_change_left: Option<GlobalId>,
    /// Lane reached by a change to the right.
    #[prost(message, optional, tag = "7")]
    pub adjacent_lane_change_right: Option<GlobalId>,
    /// Traffic-control elements of the lane.
    #[prost(message, repeated, tag = "8")]
    pub traffic_controls: Vec<GlobalId>,
}

/// A sub-message whose presence is all bench needs.
#[derive(Clone, PartialEq, Message)]
pub struct Marker {}

/// `TrafficControlElement` (the kinds bench reads).
#[derive(Clone, PartialEq, Message)]
pub struct TrafficControlElement {
    /// Local frame of the points.
    #[prost(message, optional, tag = "2")]
    pub geo_frame: Option<GeoFrame>,
    /// East deltas, cm.
    #[prost(sint32, repeated, tag = "3")]
    pub points_x_deltas_cm: Vec<i32>,
    /// North deltas, cm.
    #[prost(sint32, repeated, tag = "4")]
    pub points_y_deltas_cm: Vec<i32>,
    /// Which kind of control.
    #[prost(
        oneof = "ControlKind",
        tags = "7, 8, 9, 10, 11, 12, 13, 16, 29, 30, 31, 32, 33, 36, 37, 38, 39, 40, 41, 42, 43, 44, 45, 46, 47"
    )]
    pub kind: Option<ControlKind>,
}

/// The `oneof Type` of `TrafficControlElement` (those bench reads).
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum ControlKind {
    /// Stop sign.
    #[prost(message, tag = "7")]
    StopSign(Marker),
    /// Yield sign.
    #[prost(message, tag = "8")]
    YieldSign(Marker),
    /// A face of a traffic light, by field number: 9 flashing yellow, 10 flashing red, 11 red,
    /// 12 yellow, 13 green, 30–46 the arrow faces (left, right, upper-left, upper-right, u-turn).
    #[prost(message, tag = "9")]
    FlashingYellow(Marker),
    /// Flashing red face.
    #[prost(message, tag = "10")]
    FlashingRed(Marker),
    /// Red face.
    #[prost(message, tag = "11")]
    RedFace(Marker),
    /// Yellow face.
    #[prost(message, tag = "12")]
    YellowFace(Marker),
    /// Green face.
    #[prost(message, tag = "13")]
    GreenFace(Marker),
    /// Left arrow, red.
    #[prost(message, tag = "30")]
    LeftRed(Marker),
    /// Left arrow, green.
    #[prost(message, tag = "31")]
    LeftGreen(Marker),
    /// Right arrow, red.
    #[prost(message, tag = "32")]
    RightRed(Marker),
    /// Right arrow, green.
    #[prost(message, tag = "33")]
    RightGreen(Marker),
    /// Left arrow, yellow.
    #[prost(message, tag = "36")]
    LeftYellow(Marker),
    /// Right arrow, yellow.
    #[prost(message, tag = "37")]
    RightYellow(Marker),
    /// Upper-left arrow, red.
    #[prost(message, tag = "38")]
    UpperLeftRed(Marker),
    /// Upper-left arrow, yellow.
    #[prost(message, tag = "39")]
    UpperLeftYellow(Marker),
    /// Upper-left arrow, green.
    #[prost(message, tag = "40")]
    UpperLeftGreen(Marker),
    /// Upper-right arrow, red.
    #[prost(message, tag = "41")]
    UpperRightRed(Marker),
    /// Upper-right arrow, yellow.
    #[prost(message, tag = "42")]
    UpperRightYellow(Marker),
    /// Upper-right arrow, green.
    #[prost(message, tag = "43")]
    UpperRightGreen(Marker),
    /// U-turn arrow, red.
    #[prost(message, tag = "44")]
    UTurnRed(Marker),
    /// U-turn arrow, yellow.
    #[prost(message, tag = "45")]
    UTurnYellow(Marker),
    /// U-turn arrow, green.
    #[prost(message, tag = "46")]
    UTurnGreen(Marker),
    /// Pedestrian crosswalk.
    #[prost(message, tag = "16")]
    PedestrianCrosswalk(Marker),
    /// Traffic light.
    #[prost(message, tag = "29")]
    TrafficLight(Marker),
    /// Stop line.
    #[prost(message, tag = "47")]
    StopLine(Marker),
}

/// `Junction`.
#[derive(Clone, PartialEq, Message)]
pub struct Junction {
    /// Lanes of the junction.
    #[prost(message, repeated, tag = "3")]
    pub lanes: Vec<GlobalId>,
}

impl ControlKind {
    /// The colour a face of this kind shows when active (`None` for kinds that are not faces).
    pub fn face_colour(&self) -> Option<LightState> {
        use ControlKind::*;
        match self {
            RedFace(_) | FlashingRed(_) | LeftRed(_) | RightRed(_) | UpperLeftRed(_) | UpperRightRed(_)
            | UTurnRed(_) => Some(LightState::Red),
            YellowFace(_) | FlashingYellow(_) | LeftYellow(_) | RightYellow(_) | UpperLeftYellow(_)
            | UpperRightYellow(_) | UTurnYellow(_) => Some(LightState::Yellow),
            GreenFace(_) | LeftGreen(_) | RightGreen(_) | UpperLeftGreen(_) | UpperRightGreen(_) | UTurnGreen(_) => {
                Some(LightState::Green)
            }
            _ => None,
        }
    }
}

/// How traffic-light faces of the log reach lanes of the map.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LightLinks {
    /// Lanes controlled by each traffic light (by element id).
    pub lanes_of_light: HashMap<String, Vec<LaneId>>,
    /// Colour of each face element (by element id).
    pub face_colour: HashMap<String, LightState>,
}

impl LightLinks {
    /// The lane lights of one frame from its faces `(face_id, traffic_light_id, active)`: every
    /// lane of a light gets the colour of its active face (red before yellow before green when
    /// several are active), or `unknown` when none is. Lanes in id order.
    pub fn lane_lights(&self, faces: &[(String, String, bool)]) -> Vec<LaneLight> {
        let rank = |s: LightState| match s {
            LightState::Red => 3,
            LightState::Yellow => 2,
            LightState::Green => 1,
            LightState::Unknown => 0,
        };
        let mut state: HashMap<&str, LightState> = HashMap::new();
        for (face, light, active) in faces {
            if !self.lanes_of_light.contains_key(light) {
                continue;
            }
            let e = state.entry(light.as_str()).or_insert(LightState::Unknown);
            if let (true, Some(c)) = (*active, self.face_colour.get(face)) {
                if rank(*c) > rank(*e) {
                    *e = *c;
                }
            }
        }
        let mut out: Vec<LaneLight> = state
            .iter()
            .flat_map(|(light, s)| self.lanes_of_light[*light].iter().map(move |l| LaneLight { lane: *l, state: *s }))
            .collect();
        out.sort_by_key(|l| (l.lane, rank(l.state)));
        out.dedup_by_key(|l| l.lane);
        out
    }
}

/// WGS84 ellipsoid.
const WGS84_A: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// Local east-north-up metres at (lat, lon) degrees → ECEF metres (h₀ = 0).
pub fn enu_to_ecef(e: f64, n: f64, u: f64, lat_deg: f64, lon_deg: f64) -> [f64; 3] {
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let (sp, cp) = lat_deg.to_radians().sin_cos();
    let (sl, cl) = lon_deg.to_radians().sin_cos();
    let big_n = WGS84_A / (1.0 - e2 * sp * sp).sqrt();
    let (x0, y0, z0) = (big_n * cp * cl, big_n * cp * sl, big_n * (1.0 - e2) * sp);
    let t = cp * u - sp * n;
    let w = sp * u + cp * n;
    [x0 + cl * t - sl * e, y0 + sl * t + cl * e, z0 + w]
}

/// The inverse of an affine 4×4 `world_to_ecef`, as a function ECEF → world x, y.
pub(crate) fn ecef_to_world(world_to_ecef: &[[f64; 4]; 4]) -> Result<impl Fn([f64; 3]) -> Point, String> {
    let m = world_to_ecef;
    let r = [[m[0][0], m[0][1], m[0][2]], [m[1][0], m[1][1], m[1][2]], [m[2][0], m[2][1], m[2][2]]];
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if det.abs() < 1e-12 {
        return Err("world_to_ecef is not invertible".into());
    }
    let inv = |i: usize, j: usize| {
        let (a, b) = ((j + 1) % 3, (j + 2) % 3);
        let (c, d) = ((i + 1) % 3, (i + 2) % 3);
        (r[a][c] * r[b][d] - r[a][d] * r[b][c]) / det
    };
    let ri = [[inv(0, 0), inv(0, 1), inv(0, 2)], [inv(1, 0), inv(1, 1), inv(1, 2)]];
    let t = [m[0][3], m[1][3], m[2][3]];
    Ok(move |p: [f64; 3]| {
        let d = [p[0] - t[0], p[1] - t[1], p[2] - t[2]];
        Point::new(
            ri[0][0] * d[0] + ri[0][1] * d[1] + ri[0][2] * d[2],
            ri[1][0] * d[0] + ri[1][1] * d[1] + ri[1][2] * d[2],
        )
    })
}

fn key(id: &Option<GlobalId>) -> String {
    id.as_ref().map(|g| String::from_utf8_lossy(&g.id).into_owned()).unwrap_or_default()
}

/// Decodes cumulative cm deltas in `frame` to world points.
fn decode(xs: &[i32], ys: &[i32], frame: &Option<GeoFrame>, to_world: &dyn Fn([f64; 3]) -> Point) -> Vec<Point> {
    let origin = frame.as_ref().and_then(|f| f.origin.clone()).unwrap_or_default();
    let (lat, lon) = (origin.lat_e7 as f64 * 1e-7, origin.lng_e7 as f64 * 1e-7);
    let (mut e, mut n) = (0.0, 0.0);
    xs.iter()
        .zip(ys)
        .map(|(dx, dy)| {
            e += *dx as f64 / 100.0;
            n += *dy as f64 / 100.0;
            to_world(enu_to_ecef(e, n, 0.0, lat, lon))
        })
        .collect()
}

/// Converts a decoded map fragment into map data, with `world_to_ecef` from `meta.json`.
pub fn convert(
    fragment: &MapFragment,
    world_to_ecef: &[[f64; 4]; 4],
    id: String,
) -> Result<(MapData, LightLinks), String> {
    let to_world = ecef_to_world(world_to_ecef)?;
    let mut lane_index: HashMap<String, u32> = HashMap::new();
    let mut controls: HashMap<String, TrafficControl> = HashMap::new();
    let mut links = LightLinks::default();
    let mut junctions: Vec<String> = Vec::new();
    let (mut crosswalks, mut stop_lines) = (Vec::new(), Vec::new());
    for el in &fragment.elements {
        match el.element.as_ref().and_then(|e| e.kind.as_ref()) {
            Some(ElementKind::Lane(_)) => {
                let n = lane_index.len() as u32;
                lane_index.entry(key(&el.id)).or_insert(n);
            }
            Some(ElementKind::Junction(_)) => junctions.push(key(&el.id)),
            Some(ElementKind::TrafficControlElement(t)) => {
                let pts = decode(&t.points_x_deltas_cm, &t.points_y_deltas_cm, &t.geo_frame, &to_world);
                if let Some(c) = t.kind.as_ref().and_then(ControlKind::face_colour) {
                    links.face_colour.insert(key(&el.id), c);
                }
                match t.kind {
                    Some(ControlKind::TrafficLight(_)) => {
                        controls.insert(key(&el.id), TrafficControl::Signal);
                    }
                    Some(ControlKind::StopSign(_)) => {
                        controls.insert(key(&el.id), TrafficControl::Stop);
                    }
                    Some(ControlKind::YieldSign(_)) => {
                        controls.insert(key(&el.id), TrafficControl::Yield);
                    }
                    Some(ControlKind::PedestrianCrosswalk(_)) if pts.len() >= 3 => {
                        crosswalks.push(Crosswalk { polygon: pts })
                    }
                    Some(ControlKind::StopLine(_)) if pts.len() >= 2 => {
                        stop_lines.push(StopLine { line: pts, lanes: vec![] })
                    }
                    _ => {}
                }
            }
            None => {}
        }
    }
    let mut lanes: Vec<Lane> = Vec::with_capacity(lane_index.len());
    for el in &fragment.elements {
        let Some(ElementKind::Lane(l)) = el.element.as_ref().and_then(|e| e.kind.as_ref()) else { continue };
        if lane_index[&key(&el.id)] as usize != lanes.len() {
            continue; // a duplicate id: the first element wins
        }
        let side = |b: &Option<Boundary>| {
            b.as_ref()
                .map(|b| decode(&b.vertex_deltas_x_cm, &b.vertex_deltas_y_cm, &l.geo_frame, &to_world))
                .unwrap_or_default()
        };
        let (left, right) = (side(&l.left_boundary), side(&l.right_boundary));
        let n = left.len().max(right.len()).max(2);
        let (ls, rs) = (crate::geometry::resample(&left, n), crate::geometry::resample(&right, n));
        let centerline: Vec<Point> = ls.iter().zip(&rs).map(|(a, b)| (*a + *b) * 0.5).collect();
        let ids = |v: &[GlobalId]| -> Vec<LaneId> {
            v.iter().filter_map(|g| lane_index.get(&key(&Some(g.clone())))).map(|i| LaneId(*i)).collect()
        };
        let one = |g: &Option<GlobalId>| -> Vec<LaneId> {
            g.iter().filter_map(|g| lane_index.get(&key(&Some(g.clone())))).map(|i| LaneId(*i)).collect()
        };
        let control = l
            .traffic_controls
            .iter()
            .filter_map(|g| controls.get(&key(&Some(g.clone()))))
            .copied()
            .next()
            .unwrap_or(TrafficControl::None);
        for g in &l.traffic_controls {
            let k = key(&Some(g.clone()));
            if controls.get(&k) == Some(&TrafficControl::Signal) {
                links.lanes_of_light.entry(k).or_default().push(LaneId(lanes.len() as u32));
            }
        }
        lanes.push(Lane {
            id: LaneId(lanes.len() as u32),
            source_id: key(&el.id),
            centerline,
            left_boundary: left,
            right_boundary: right,
            successors: ids(&l.lanes_ahead),
            predecessors: vec![],
            left_neighbours: one(&l.adjacent_lane_change_left),
            right_neighbours: one(&l.adjacent_lane_change_right),
            traffic_control: control,
            in_junction: junctions.contains(&key(&l.parent_segment_or_junction)),
            speed_limit_mps: None,
        });
    }
    for i in 0..lanes.len() {
        for s in lanes[i].successors.clone() {
            lanes[s.0 as usize].predecessors.push(LaneId(i as u32));
        }
    }
    Ok((MapData { id, lanes, crosswalks, stop_lines, ..Default::default() }, links))
}

/// Reads `semantic_map.pb` and `meta.json` into map data.
pub fn read(pb: &Path, meta_json: &Path) -> Result<(MapData, LightLinks), SceneError> {
    let corrupt = |p: &Path, what: String| SceneError::Corrupt { path: p.to_path_buf(), what };
    let bytes = std::fs::read(pb).map_err(|source| SceneError::Io { path: pb.to_path_buf(), source })?;
    let fragment =
        MapFragment::decode(bytes.as_slice()).map_err(|e| corrupt(pb, format!("not an l5kit MapFragment: {e}")))?;
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(meta_json)
            .map_err(|source| SceneError::Io { path: meta_json.to_path_buf(), source })?,
    )
    .map_err(|e| corrupt(meta_json, format!("bad JSON: {e}")))?;
    let m: [[f64; 4]; 4] = serde_json::from_value(meta["world_to_ecef"].clone())
        .map_err(|e| corrupt(meta_json, format!("world_to_ecef is not a 4×4 matrix: {e}")))?;
    convert(&fragment, &m, format!("lyft-l5:{}", pb.display())).map_err(|e| corrupt(meta_json, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDENTITY: [[f64; 4]; 4] =
        [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];

    #[test]
    fn enu_to_ecef_by_hand() {
        // At lat 0, lon 0 the ENU axes are (e, n, u) = (Y, Z, X) of ECEF, and the origin is (a, 0, 0).
        let p = enu_to_ecef(1.0, 2.0, 3.0, 0.0, 0.0);
        assert!((p[0] - (WGS84_A + 3.0)).abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-9 && (p[2] - 2.0).abs() < 1e-9);
        // At the north pole, up is +Z and the origin is (0, 0, b).
        let b = WGS84_A * (1.0 - WGS84_F);
        let q = enu_to_ecef(0.0, 0.0, 5.0, 90.0, 0.0);
        assert!(q[0].abs() < 1e-6 && q[1].abs() < 1e-6 && (q[2] - (b + 5.0)).abs() < 1e-6);
    }

    #[test]
    fn ecef_to_world_inverts_world_to_ecef() {
        let m = [
            [0.846617444, 0.323463078, -0.422623402, -2698767.44],
            [-0.532201938, 0.514559352, -0.672301845, -4293151.58],
            [-3.05311332e-16, 0.794103464, 0.6077826, 3855164.76],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let to_world = ecef_to_world(&m).unwrap();
        let (wx, wy, wz) = (120.0, -340.0, 12.0);
        let ecef = [
            m[0][0] * wx + m[0][1] * wy + m[0][2] * wz + m[0][3],
            m[1][0] * wx + m[1][1] * wy + m[1][2] * wz + m[1][3],
            m[2][0] * wx + m[2][1] * wy + m[2][2] * wz + m[2][3],
        ];
        let p = to_world(ecef);
        assert!((p.x - wx).abs() < 1e-6 && (p.y - wy).abs() < 1e-6, "{p:?}");
    }

    fn gid(s: &str) -> Option<GlobalId> {
        Some(GlobalId { id: s.as_bytes().to_vec() })
    }

    #[test]
    fn a_map_encoded_here_decodes_back() {
        let frame = Some(GeoFrame { origin: Some(GeoLocation { lat_e7: 0, lng_e7: 0 }), bearing_degrees: 0.0 });
        let boundary = |y: i32| {
            Some(Boundary {
                vertex_deltas_x_cm: vec![0, 1000, 1000],
                vertex_deltas_y_cm: vec![y, 0, 0],
                vertex_deltas_z_cm: vec![0, 0, 0],
            })
        };
        let lane = |id: &str, ahead: Vec<Option<GlobalId>>, parent: &str, controls: Vec<Option<GlobalId>>| MapElement {
            id: gid(id),
            element: Some(Element {
                kind: Some(ElementKind::Lane(LaneMsg {
                    parent_segment_or_junction: gid(parent),
                    geo_frame: frame.clone(),
                    left_boundary: boundary(175),
                    right_boundary: boundary(-175),
                    lanes_ahead: ahead.into_iter().flatten().collect(),
                    adjacent_lane_change_left: None,
                    adjacent_lane_change_right: None,
                    traffic_controls: controls.into_iter().flatten().collect(),
                })),
            }),
        };
        let tce = |id: &str, kind: ControlKind, xs: Vec<i32>, ys: Vec<i32>| MapElement {
            id: gid(id),
            element: Some(Element {
                kind: Some(ElementKind::TrafficControlElement(TrafficControlElement {
                    geo_frame: frame.clone(),
                    points_x_deltas_cm: xs,
                    points_y_deltas_cm: ys,
                    kind: Some(kind),
                })),
            }),
        };
        let fragment = MapFragment {
            name: "test".into(),
            elements: vec![
                lane("a", vec![gid("b")], "seg", vec![gid("light")]),
                lane("b", vec![], "junc", vec![]),
                tce("light", ControlKind::TrafficLight(Marker {}), vec![], vec![]),
                tce("cw", ControlKind::PedestrianCrosswalk(Marker {}), vec![0, 300, 0, -300], vec![0, 0, 400, 0]),
                MapElement {
                    id: gid("junc"),
                    element: Some(Element { kind: Some(ElementKind::Junction(Junction { lanes: vec![] })) }),
                },
            ],
        };
        let bytes = fragment.encode_to_vec();
        let back = MapFragment::decode(bytes.as_slice()).unwrap();
        assert_eq!(back, fragment);
        // ECEF at (lat 0, lon 0) has x = a + up, y = east, z = north: make world = (east, north).
        let world_to_ecef =
            [[0.0, 0.0, 1.0, WGS84_A], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
        let (map, links) = convert(&back, &world_to_ecef, "t".into()).unwrap();
        assert_eq!(links.lanes_of_light["light"], vec![LaneId(0)]);
        assert_eq!(map.lanes.len(), 2);
        let a = &map.lanes[0];
        assert_eq!(a.source_id, "a");
        assert_eq!(a.successors, vec![LaneId(1)]);
        assert_eq!(map.lanes[1].predecessors, vec![LaneId(0)]);
        assert_eq!(a.traffic_control, TrafficControl::Signal);
        assert!(!a.in_junction && map.lanes[1].in_junction);
        // Left boundary starts 1.75 m north of the origin, centerline runs east along y = 0 for 20 m.
        assert!((a.left_boundary[0].y - 1.75).abs() < 1e-6 && a.left_boundary[0].x.abs() < 1e-6);
        let end = a.centerline.last().unwrap();
        assert!((end.x - 20.0).abs() < 1e-6 && end.y.abs() < 1e-6, "{end:?}");
        assert_eq!(map.crosswalks.len(), 1);
        let c = &map.crosswalks[0].polygon;
        assert!((c[2].x - 3.0).abs() < 1e-6 && (c[2].y - 4.0).abs() < 1e-6);
        let _ = IDENTITY;
    }

    #[test]
    fn active_faces_colour_their_lanes() {
        let mut links = LightLinks::default();
        links.lanes_of_light.insert("tl1".into(), vec![LaneId(2), LaneId(5)]);
        links.lanes_of_light.insert("tl2".into(), vec![LaneId(3)]);
        links.face_colour.insert("red1".into(), LightState::Red);
        links.face_colour.insert("green1".into(), LightState::Green);
        links.face_colour.insert("green2".into(), LightState::Green);
        let f = |a: &str, b: &str, on: bool| (a.to_string(), b.to_string(), on);
        let lights = links.lane_lights(&[
            f("red1", "tl1", false),
            f("green1", "tl1", true),
            f("green2", "tl2", false),
            f("x", "other", true),
        ]);
        let want = vec![
            LaneLight { lane: LaneId(2), state: LightState::Green },
            LaneLight { lane: LaneId(3), state: LightState::Unknown },
            LaneLight { lane: LaneId(5), state: LightState::Green },
        ];
        assert_eq!(lights, want);
        let lights = links.lane_lights(&[f("red1", "tl1", true), f("green1", "tl1", true)]);
        assert_eq!(lights[0].state, LightState::Red, "red wins over green");
    }
}
