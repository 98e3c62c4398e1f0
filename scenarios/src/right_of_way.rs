//! Which junction movements must give way now, from the map and the agents in view.
//!
//! A lane inside a junction (a connector) conflicts with the junction lanes from other
//! approaches whose centerlines come within [`CONFLICT_M`] of its own, and crosses the
//! crosswalks its centerline runs through. Both follow from the map's geometry alone and are
//! worked out once per map ([`Map::junction_relations`]). A movement is blocked when a
//! pedestrian stands inside a crosswalk it crosses ahead of the ego, or, before the ego has
//! entered it, a vehicle is on a conflicting lane: the two reasons the drivers of the generated
//! world wait with their way ahead clear (an instrumented traffic model put them at 80 % and
//! 18 % of such waits). It is the kind of test a rule planner makes, taken from what a planner
//! sees, not from the traffic model's own reservations.

use crate::geometry::{bounding_box, point_in_polygon, polyline_length, resample, wrap_angle, Point};
use crate::map::{LaneId, Map, MapData};
use crate::model::{AgentKind, AgentState};

/// Junction lanes from different approaches whose centerlines come this close conflict, m (a
/// car's width and a little).
pub const CONFLICT_M: f64 = 2.6;
/// A vehicle whose centre is this close to a lane's centerline, heading along it within 45°,
/// is on that lane, m.
pub const ON_CONFLICT_M: f64 = 1.5;

/// What a junction lane must give way to.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JunctionRelations {
    /// The junction lanes from other approaches (no predecessor in common) that come within
    /// [`CONFLICT_M`] of this one, by id.
    pub conflicts: Vec<LaneId>,
    /// The crosswalks the centerline runs through, with the last centerline sample inside each
    /// (where the lane leaves it).
    pub crossings: Vec<(usize, Point)>,
}

/// The relations of every lane of `data`, by lane id (empty for a lane outside a junction).
pub(crate) fn relations(data: &MapData) -> Vec<JunctionRelations> {
    let dense: Vec<Option<Vec<Point>>> = data
        .lanes
        .iter()
        .map(|l| {
            l.in_junction.then(|| {
                let length = polyline_length(&l.centerline);
                resample(&l.centerline, (length.ceil() as usize + 1).max(2))
            })
        })
        .collect();
    let boxes: Vec<[f64; 4]> =
        dense.iter().map(|d| d.as_ref().map(|p| bounding_box(p.iter().copied())).unwrap_or([0.0; 4])).collect();
    let crosswalk_boxes: Vec<[f64; 4]> =
        data.crosswalks.iter().map(|c| bounding_box(c.polygon.iter().copied())).collect();
    let mut out = vec![JunctionRelations::default(); data.lanes.len()];
    for x in 0..data.lanes.len() {
        let Some(px) = &dense[x] else { continue };
        for y in x + 1..data.lanes.len() {
            let Some(py) = &dense[y] else { continue };
            if !boxes_within(&boxes[x], &boxes[y], CONFLICT_M) {
                continue;
            }
            let shared = data.lanes[x].predecessors.iter().any(|p| data.lanes[y].predecessors.contains(p));
            if shared {
                continue;
            }
            if px.iter().any(|p| py.iter().any(|q| p.distance(*q) < CONFLICT_M)) {
                out[x].conflicts.push(data.lanes[y].id);
                out[y].conflicts.push(data.lanes[x].id);
            }
        }
        for (c, cw) in data.crosswalks.iter().enumerate() {
            if !boxes_within(&boxes[x], &crosswalk_boxes[c], 0.0) {
                continue;
            }
            if let Some(last) = px.iter().rev().find(|p| point_in_polygon(**p, &cw.polygon)) {
                out[x].crossings.push((c, *last));
            }
        }
    }
    out
}

/// Whether boxes `a` and `b` (`[min x, min y, max x, max y]`) come within `margin_m` of each
/// other along both axes.
fn boxes_within(a: &[f64; 4], b: &[f64; 4], margin_m: f64) -> bool {
    a[0] <= b[2] + margin_m && b[0] <= a[2] + margin_m && a[1] <= b[3] + margin_m && b[1] <= a[3] + margin_m
}

/// Whether the movement along junction lane `lane` is blocked for an ego at `ego` heading
/// `ego_yaw_rad`, by the `agents` now within `radius_m` of it: a pedestrian inside a crosswalk
/// the lane crosses where the lane leaves that crosswalk ahead of the ego, or, while the lane
/// still starts ahead of the ego, a vehicle (not a pedestrian) on a conflicting lane. A lane
/// outside a junction is never blocked.
pub fn movement_blocked(
    map: &Map,
    lane: LaneId,
    ego: Point,
    ego_yaw_rad: f64,
    agents: &[AgentState],
    radius_m: f64,
) -> bool {
    let relations = map.junction_relations(lane);
    if relations.conflicts.is_empty() && relations.crossings.is_empty() {
        return false;
    }
    // How far ahead of the ego a point lies along its heading.
    let (sin, cos) = ego_yaw_rad.sin_cos();
    let ahead = |p: Point| (p.x - ego.x) * cos + (p.y - ego.y) * sin;
    let r2 = radius_m * radius_m;
    let near = |a: &&AgentState| {
        let d = a.centroid - ego;
        d.x * d.x + d.y * d.y < r2
    };
    // Vehicles count only while the ego has not entered the lane.
    let not_entered = ahead(map.lane(lane).centerline.first().copied().unwrap_or(ego)) > 0.0;
    agents.iter().filter(near).any(|a| {
        if a.kind == AgentKind::Pedestrian {
            relations
                .crossings
                .iter()
                .any(|(cw, exit)| ahead(*exit) > 0.0 && point_in_polygon(a.centroid, &map.crosswalks()[*cw].polygon))
        } else {
            not_entered
                && relations.conflicts.iter().any(|&c| {
                    let at = map.nearest_on_lane(c, a.centroid);
                    at.distance_m < ON_CONFLICT_M
                        && wrap_angle(at.heading_rad - a.yaw_rad).abs() < std::f64::consts::FRAC_PI_4
                })
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{test_lane, Crosswalk, TrafficControl};
    use crate::model::Extent;

    /// A four-way junction around the origin: approach 0 from the west (x −40 → −10) into
    /// straight connector 1 (x −10 → 10); approach 2 from the south (y −40 → −10) into straight
    /// connector 3 (y −10 → 10), which crosses connector 1; connector 4 from approach 0 too,
    /// turning right (southward) and sharing its predecessor with connector 1. A crosswalk spans
    /// connector 1's far end (x 6 → 9).
    fn junction() -> Map {
        let p = Point::new;
        let mut lanes = vec![
            test_lane(0, vec![p(-40.0, 0.0), p(-10.0, 0.0)], TrafficControl::None, false),
            test_lane(1, vec![p(-10.0, 0.0), p(10.0, 0.0)], TrafficControl::None, true),
            test_lane(2, vec![p(0.5, -40.0), p(0.5, -10.0)], TrafficControl::None, false),
            test_lane(3, vec![p(0.5, -10.0), p(0.5, 10.0)], TrafficControl::None, true),
            test_lane(4, vec![p(-10.0, 0.0), p(-6.0, -1.0), p(-4.0, -4.0), p(-3.5, -10.0)], TrafficControl::None, true),
        ];
        lanes[1].predecessors = vec![LaneId(0)];
        lanes[4].predecessors = vec![LaneId(0)];
        lanes[3].predecessors = vec![LaneId(2)];
        let crosswalk = Crosswalk { polygon: vec![p(6.0, -6.0), p(9.0, -6.0), p(9.0, 6.0), p(6.0, 6.0)] };
        Map::new(MapData {
            id: "junction".into(),
            lanes,
            crosswalks: vec![crosswalk],
            stop_lines: vec![],
            drivable_areas: vec![],
            road_edges: vec![],
        })
    }

    fn agent(kind: AgentKind, x: f64, y: f64, yaw_rad: f64) -> AgentState {
        AgentState {
            track_id: 1,
            kind,
            centroid: Point::new(x, y),
            yaw_rad,
            extent: Extent { length_m: 4.5, width_m: 1.9 },
            velocity_mps: Point::new(0.0, 0.0),
        }
    }

    #[test]
    fn conflicts_are_crossing_lanes_of_other_approaches_and_crossings_their_crosswalks() {
        let map = junction();
        let of = |i: u32| map.junction_relations(LaneId(i));
        assert_eq!(of(1).conflicts, vec![LaneId(3)]);
        // Connector 4 shares connector 1's approach (no conflict with it) and ends at x = −3.5,
        // 4 m west of connector 3: no conflict either.
        assert_eq!(of(3).conflicts, vec![LaneId(1)]);
        assert!(of(4).conflicts.is_empty());
        assert_eq!(of(1).crossings.len(), 1);
        assert_eq!(of(1).crossings[0].0, 0);
        assert!((of(1).crossings[0].1.x - 9.0).abs() < 1.5, "{:?}", of(1).crossings);
        assert!(of(3).crossings.is_empty() && of(0) == &JunctionRelations::default());
    }

    #[test]
    fn a_pedestrian_on_a_crossed_crosswalk_ahead_blocks_the_movement() {
        let map = junction();
        let ego = Point::new(-14.0, 0.0);
        let ped = [agent(AgentKind::Pedestrian, 7.5, 2.0, 1.57)];
        assert!(movement_blocked(&map, LaneId(1), ego, 0.0, &ped, 35.0));
        // Not the turn, which does not cross it; not once the ego is past the crosswalk; not
        // out of reach; not a pedestrian beside the crosswalk.
        assert!(!movement_blocked(&map, LaneId(4), ego, 0.0, &ped, 35.0));
        assert!(!movement_blocked(&map, LaneId(1), Point::new(12.0, 0.0), 0.0, &ped, 35.0));
        assert!(!movement_blocked(&map, LaneId(1), ego, 0.0, &ped, 20.0));
        let beside = [agent(AgentKind::Pedestrian, 11.0, 2.0, 1.57)];
        assert!(!movement_blocked(&map, LaneId(1), ego, 0.0, &beside, 35.0));
        // The ego already inside the junction still gives way to it.
        assert!(movement_blocked(&map, LaneId(1), Point::new(-2.0, 0.0), 0.0, &ped, 35.0));
    }

    #[test]
    fn a_vehicle_on_a_conflicting_lane_blocks_the_movement_until_the_ego_enters_it() {
        let map = junction();
        let ego = Point::new(-14.0, 0.0);
        let north = std::f64::consts::FRAC_PI_2;
        let crossing = [agent(AgentKind::Car, 0.5, -5.0, north)];
        assert!(movement_blocked(&map, LaneId(1), ego, 0.0, &crossing, 35.0));
        // Once inside the connector the ego has taken it.
        assert!(!movement_blocked(&map, LaneId(1), Point::new(-8.0, 0.0), 0.0, &crossing, 35.0));
        // A vehicle still on its approach, one heading against the lane, a pedestrian on it:
        // none of them holds the conflicting movement.
        let waiting = [agent(AgentKind::Car, 0.5, -15.0, north)];
        assert!(!movement_blocked(&map, LaneId(1), ego, 0.0, &waiting, 35.0));
        let against = [agent(AgentKind::Car, 0.5, -5.0, -north)];
        assert!(!movement_blocked(&map, LaneId(1), ego, 0.0, &against, 35.0));
        let walker = [agent(AgentKind::Pedestrian, 0.5, -5.0, north)];
        assert!(!movement_blocked(&map, LaneId(1), ego, 0.0, &walker, 35.0));
        // A lane outside the junction is never blocked.
        assert!(!movement_blocked(&map, LaneId(0), ego, 0.0, &crossing, 35.0));
    }
}
