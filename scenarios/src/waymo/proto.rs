//! The subset of Waymo Open Motion's `Scenario` protobuf (package `waymo.open_dataset`, proto2)
//! that bench reads, written from the public field numbers of `scenario.proto` and `map.proto`.
//! Fields not listed here (lidar, camera tokens, speed bumps, driveways, prediction targets) are
//! skipped by the decoder.

use prost::Message;

/// `Scenario`.
#[derive(Clone, PartialEq, Message)]
pub struct Scenario {
    /// Time of each step, s.
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub timestamps_seconds: Vec<f64>,
    /// Object tracks, each with one state per step.
    #[prost(message, repeated, tag = "2")]
    pub tracks: Vec<Track>,
    /// Scenario id.
    #[prost(string, optional, tag = "5")]
    pub scenario_id: Option<String>,
    /// Index into `tracks` of the autonomous vehicle.
    #[prost(int32, optional, tag = "6")]
    pub sdc_track_index: Option<i32>,
    /// Traffic-signal states, one entry per step.
    #[prost(message, repeated, tag = "7")]
    pub dynamic_map_states: Vec<DynamicMapState>,
    /// Static map features.
    #[prost(message, repeated, tag = "8")]
    pub map_features: Vec<MapFeature>,
    /// Index of the current time step (history before, future after).
    #[prost(int32, optional, tag = "10")]
    pub current_time_index: Option<i32>,
}

/// `ObjectState`: one track at one step.
#[derive(Clone, PartialEq, Message)]
pub struct ObjectState {
    /// Box centre x, m.
    #[prost(double, optional, tag = "2")]
    pub center_x: Option<f64>,
    /// Box centre y, m.
    #[prost(double, optional, tag = "3")]
    pub center_y: Option<f64>,
    /// Box length, m.
    #[prost(float, optional, tag = "5")]
    pub length: Option<f32>,
    /// Box width, m.
    #[prost(float, optional, tag = "6")]
    pub width: Option<f32>,
    /// Heading, rad, counter-clockwise from +x.
    #[prost(float, optional, tag = "8")]
    pub heading: Option<f32>,
    /// Velocity x, m/s.
    #[prost(float, optional, tag = "9")]
    pub velocity_x: Option<f32>,
    /// Velocity y, m/s.
    #[prost(float, optional, tag = "10")]
    pub velocity_y: Option<f32>,
    /// False where the state is missing.
    #[prost(bool, optional, tag = "11")]
    pub valid: Option<bool>,
}

/// `Track`.
#[derive(Clone, PartialEq, Message)]
pub struct Track {
    /// Object id (non-negative).
    #[prost(int32, optional, tag = "1")]
    pub id: Option<i32>,
    /// `ObjectType`: 0 unset, 1 vehicle, 2 pedestrian, 3 cyclist, 4 other.
    #[prost(int32, optional, tag = "2")]
    pub object_type: Option<i32>,
    /// One state per step.
    #[prost(message, repeated, tag = "3")]
    pub states: Vec<ObjectState>,
}

/// `DynamicMapState`.
#[derive(Clone, PartialEq, Message)]
pub struct DynamicMapState {
    /// Signal state of each observed controlled lane.
    #[prost(message, repeated, tag = "1")]
    pub lane_states: Vec<TrafficSignalLaneState>,
}

/// `TrafficSignalLaneState`.
#[derive(Clone, PartialEq, Message)]
pub struct TrafficSignalLaneState {
    /// Id of the controlled lane's map feature.
    #[prost(int64, optional, tag = "1")]
    pub lane: Option<i64>,
    /// `State`: 0 unknown; 1–3 arrow stop, caution, go; 4–6 stop, caution, go; 7–8 flashing
    /// stop, flashing caution.
    #[prost(int32, optional, tag = "2")]
    pub state: Option<i32>,
    /// Where traffic stops on the lane.
    #[prost(message, optional, tag = "3")]
    pub stop_point: Option<MapPoint>,
}

/// `MapPoint`, m.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct MapPoint {
    /// x, m.
    #[prost(double, optional, tag = "1")]
    pub x: Option<f64>,
    /// y, m.
    #[prost(double, optional, tag = "2")]
    pub y: Option<f64>,
}

/// `MapFeature`.
#[derive(Clone, PartialEq, Message)]
pub struct MapFeature {
    /// Feature id.
    #[prost(int64, optional, tag = "1")]
    pub id: Option<i64>,
    /// The feature's data.
    #[prost(oneof = "FeatureData", tags = "3, 4, 5, 7, 8")]
    pub data: Option<FeatureData>,
}

/// The `oneof feature_data` of `MapFeature` (the kinds bench reads).
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum FeatureData {
    /// A lane centre.
    #[prost(message, tag = "3")]
    Lane(LaneCenter),
    /// A painted road line.
    #[prost(message, tag = "4")]
    RoadLine(Polyline),
    /// A road edge (curb, median).
    #[prost(message, tag = "5")]
    RoadEdge(Polyline),
    /// A stop sign.
    #[prost(message, tag = "7")]
    StopSign(StopSign),
    /// A crosswalk.
    #[prost(message, tag = "8")]
    Crosswalk(Polygon),
}

/// `RoadLine` and `RoadEdge` share this layout: `type` = 1, `polyline` = 2.
#[derive(Clone, PartialEq, Message)]
pub struct Polyline {
    /// Line or edge type.
    #[prost(int32, optional, tag = "1")]
    pub kind: Option<i32>,
    /// Points.
    #[prost(message, repeated, tag = "2")]
    pub polyline: Vec<MapPoint>,
}

/// `Crosswalk`: a closed polygon.
#[derive(Clone, PartialEq, Message)]
pub struct Polygon {
    /// Outline.
    #[prost(message, repeated, tag = "1")]
    pub polygon: Vec<MapPoint>,
}

/// `StopSign`.
#[derive(Clone, PartialEq, Message)]
pub struct StopSign {
    /// Controlled lanes.
    #[prost(int64, repeated, packed = "false", tag = "1")]
    pub lane: Vec<i64>,
    /// Where the sign stands.
    #[prost(message, optional, tag = "2")]
    pub position: Option<MapPoint>,
}

/// `BoundarySegment`: part of a lane bordered by one road line or edge.
#[derive(Clone, PartialEq, Message)]
pub struct BoundarySegment {
    /// First lane polyline index the boundary covers.
    #[prost(int32, optional, tag = "1")]
    pub lane_start_index: Option<i32>,
    /// Last lane polyline index the boundary covers.
    #[prost(int32, optional, tag = "2")]
    pub lane_end_index: Option<i32>,
    /// Id of the road line or edge feature.
    #[prost(int64, optional, tag = "3")]
    pub boundary_feature_id: Option<i64>,
}

/// `LaneNeighbor`.
#[derive(Clone, PartialEq, Message)]
pub struct LaneNeighbor {
    /// The neighbour lane's id.
    #[prost(int64, optional, tag = "1")]
    pub feature_id: Option<i64>,
}

/// `LaneCenter`.
#[derive(Clone, PartialEq, Message)]
pub struct LaneCenter {
    /// Speed limit, mph.
    #[prost(double, optional, tag = "1")]
    pub speed_limit_mph: Option<f64>,
    /// `LaneType`: 0 undefined, 1 freeway, 2 surface street, 3 bike lane.
    #[prost(int32, optional, tag = "2")]
    pub kind: Option<i32>,
    /// Whether the lane interpolates between two others (junction connectors).
    #[prost(bool, optional, tag = "3")]
    pub interpolating: Option<bool>,
    /// Centre polyline in the direction of travel.
    #[prost(message, repeated, tag = "8")]
    pub polyline: Vec<MapPoint>,
    /// Lanes this one may be entered from.
    #[prost(int64, repeated, tag = "9")]
    pub entry_lanes: Vec<i64>,
    /// Lanes this one may exit to.
    #[prost(int64, repeated, tag = "10")]
    pub exit_lanes: Vec<i64>,
    /// Neighbours to the left, same direction.
    #[prost(message, repeated, tag = "11")]
    pub left_neighbors: Vec<LaneNeighbor>,
    /// Neighbours to the right, same direction.
    #[prost(message, repeated, tag = "12")]
    pub right_neighbors: Vec<LaneNeighbor>,
    /// Boundaries to the left, by polyline index range.
    #[prost(message, repeated, tag = "13")]
    pub left_boundaries: Vec<BoundarySegment>,
    /// Boundaries to the right.
    #[prost(message, repeated, tag = "14")]
    pub right_boundaries: Vec<BoundarySegment>,
}
