//! The route of a scene: the ordered lanes the logged ego drives through from its first frame to
//! its last, found by matching the logged ego path to the lane graph, as nuPlan gives planners
//! their route roadblocks and Waymax its route paths.
//!
//! The matching is heading-aware and follows the graph. At each frame the lanes within
//! [`MATCH_RADIUS_M`] whose direction at their nearest point is within 45° of the ego's heading
//! are candidates. The ego stays on its current lane while that lane is a candidate and it has
//! not reached its end; otherwise the next lane is chosen among the successors of the current one
//! (the lanes two successor steps away too, where a short lane was passed within a frame), then
//! its left and right neighbours (a lane change is a neighbour step), then any candidate (the ego
//! left the graph, or the log starts mid-junction). Where several successors start at the same
//! place (the connectors of a junction), each is scored by how close the next
//! [`LOOKAHEAD_FRAMES`] logged positions stay to it, and the one the ego follows is kept: the
//! matcher has the whole log, so it need not guess at a fork.
//!
//! The same function serves every source (generated scenes, Lyft, Waymo, Argoverse 2), so a route
//! always means the same thing; [`coverage`] says how well a route explains its log.

use crate::geometry::{wrap_angle, Point};
use crate::map::{LaneId, LanePoint, Map};
use crate::model::Scene;

/// Farthest a logged ego position may be from a lane's centerline for it to be on the lane, m.
pub const MATCH_RADIUS_M: f64 = 3.0;
/// Logged positions ahead that decide between lanes starting at the same place.
pub const LOOKAHEAD_FRAMES: usize = 30;
/// The heading tolerance of a candidate lane, rad (45°).
const ALIGNED_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// A lane within this much of its end (m) is left for the next one.
const END_MARGIN_M: f64 = 0.5;

/// Whether a vehicle at `p` heading `yaw_rad` is on lane `id` (within `radius_m`, aligned within
/// 45°): where on it, if so.
pub fn is_on(map: &Map, id: LaneId, p: Point, yaw_rad: f64, radius_m: f64) -> Option<LanePoint> {
    let o = map.nearest_on_lane(id, p);
    (o.distance_m <= radius_m && wrap_angle(o.heading_rad - yaw_rad).abs() < ALIGNED_RAD).then_some(o)
}

/// How far the positions `ahead` stay from lane `id` and what follows it: the mean over them of
/// the distance to the nearest of the lane and its successors, capped at twice the match radius.
fn follow_score(map: &Map, id: LaneId, ahead: &[Point]) -> f64 {
    if ahead.is_empty() {
        return 0.0;
    }
    let lanes: Vec<LaneId> = std::iter::once(id).chain(map.lane(id).successors.iter().copied()).collect();
    let cap = 2.0 * MATCH_RADIUS_M;
    ahead.iter().map(|&p| lanes.iter().map(|&l| map.nearest_on_lane(l, p).distance_m).fold(cap, f64::min)).sum::<f64>()
        / ahead.len() as f64
}

/// Matches the path `poses` (position and heading, in time order) to the lane graph of `map`:
/// the ordered lanes it drives through, each once per visit.
pub fn match_path(map: &Map, poses: &[(Point, f64)]) -> Vec<LaneId> {
    let mut route: Vec<LaneId> = Vec::new();
    for (t, &(p, yaw)) in poses.iter().enumerate() {
        let current = route.last().copied();
        if let Some(cur) = current {
            if is_on(map, cur, p, yaw, MATCH_RADIUS_M).is_some_and(|o| o.to_end_m > END_MARGIN_M) {
                continue;
            }
        }
        let candidates: Vec<(LaneId, LanePoint)> = map
            .nearest_lanes(p, MATCH_RADIUS_M, 16)
            .into_iter()
            .filter_map(|(id, _)| is_on(map, id, p, yaw, MATCH_RADIUS_M).map(|o| (id, o)))
            .collect();
        if candidates.is_empty() {
            continue;
        }
        let ahead: Vec<Point> = poses[t..(t + LOOKAHEAD_FRAMES).min(poses.len())].iter().map(|q| q.0).collect();
        // The groups of preferred next lanes, best first.
        let groups: Vec<Vec<LaneId>> = match current {
            None => vec![],
            Some(cur) => {
                let lane = map.lane(cur);
                let second: Vec<LaneId> =
                    lane.successors.iter().flat_map(|s| map.lane(*s).successors.iter().copied()).collect();
                let neighbours: Vec<LaneId> =
                    lane.left_neighbours.iter().chain(&lane.right_neighbours).copied().collect();
                vec![lane.successors.clone(), second, neighbours]
            }
        };
        let pick = |allowed: &dyn Fn(LaneId) -> bool| -> Option<LaneId> {
            let mut best: Option<(f64, f64, LaneId)> = None;
            for &(id, o) in candidates.iter().filter(|(id, _)| Some(*id) != current && allowed(*id)) {
                let key = (follow_score(map, id, &ahead), o.distance_m, id);
                if best.is_none_or(|b| (key.0, key.1, key.2 .0) < (b.0, b.1, b.2 .0)) {
                    best = Some(key);
                }
            }
            best.map(|b| b.2)
        };
        let next = groups.iter().find_map(|g| pick(&|id| g.contains(&id))).or_else(|| {
            if current.is_some_and(|c| candidates.iter().any(|(id, _)| *id == c)) {
                None
            } else {
                pick(&|_| true)
            }
        });
        let Some(next) = next else { continue };
        if let Some(cur) = current {
            // A lane two successor steps on: the short lane between is part of the route.
            if !map.lane(cur).successors.contains(&next) {
                if let Some(mid) = map.lane(cur).successors.iter().find(|s| map.lane(**s).successors.contains(&next)) {
                    route.push(*mid);
                }
            }
        }
        route.push(next);
    }
    route
}

/// The route of `scene`: its logged ego path matched to its map ([`match_path`]).
pub fn route_of(scene: &Scene) -> Vec<LaneId> {
    let poses: Vec<(Point, f64)> = scene.frames.iter().map(|f| (f.ego.position, f.ego.yaw_rad)).collect();
    match_path(&scene.map, &poses)
}

/// Largest distance of a logged ego position to a route lane for [`coverage`], m.
pub const COVERAGE_RADIUS_M: f64 = 2.0;
/// Largest heading difference for [`coverage`], rad (30°).
pub const COVERAGE_HEADING_RAD: f64 = std::f64::consts::FRAC_PI_6;

/// The share of logged ego frames of `scene` within [`COVERAGE_RADIUS_M`] of some lane of `route`
/// and heading within [`COVERAGE_HEADING_RAD`] of it: 1 when the route explains the whole log.
pub fn coverage(scene: &Scene, route: &[LaneId]) -> f64 {
    if scene.frames.is_empty() {
        return 1.0;
    }
    let covered = scene
        .frames
        .iter()
        .filter(|f| {
            route.iter().any(|&id| {
                let o = scene.map.nearest_on_lane(id, f.ego.position);
                o.distance_m <= COVERAGE_RADIUS_M
                    && wrap_angle(o.heading_rad - f.ego.yaw_rad).abs() <= COVERAGE_HEADING_RAD
            })
        })
        .count();
    covered as f64 / scene.frames.len() as f64
}

/// A scene's route, matched on first use and kept with the scene ([`Scene::route`];
/// [`crate::model::Derived`]: not serialised, not compared, so the scene hash and the scene store
/// do not change).
pub type RouteCache = crate::model::Derived<Vec<LaneId>>;

impl RouteCache {
    /// The route of `scene`, matched now if it was not yet.
    pub fn get(&self, scene: &Scene) -> &[LaneId] {
        self.get_or_init(|| route_of(scene))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{test_lane, MapData, TrafficControl};

    /// A two-lane road east into a junction (lane 1 is lane 0's left neighbour), where lane 1 goes
    /// straight on (connector 2, then road 4) or turns left (connector 3, then road 5 north).
    fn junction() -> Map {
        let line = |a: Point, b: Point| -> Vec<Point> {
            let n = (a.distance(b) / 2.0).ceil() as usize;
            (0..=n).map(|k| a + (b - a) * (k as f64 / n as f64)).collect()
        };
        let arc: Vec<Point> = (0..=18)
            .map(|k| {
                let th = std::f64::consts::FRAC_PI_2 * k as f64 / 18.0;
                Point::new(13.5 * th.sin(), 17.0 - 13.5 * th.cos())
            })
            .collect();
        let mut lanes = vec![
            test_lane(0, line(Point::new(-100.0, 0.0), Point::new(0.0, 0.0)), TrafficControl::None, false),
            test_lane(1, line(Point::new(-100.0, 3.5), Point::new(0.0, 3.5)), TrafficControl::None, false),
            test_lane(2, line(Point::new(0.0, 3.5), Point::new(20.0, 3.5)), TrafficControl::None, true),
            test_lane(3, arc, TrafficControl::None, true),
            test_lane(4, line(Point::new(20.0, 3.5), Point::new(120.0, 3.5)), TrafficControl::None, false),
            test_lane(5, line(Point::new(13.5, 17.0), Point::new(13.5, 117.0)), TrafficControl::None, false),
        ];
        lanes[0].left_neighbours = vec![LaneId(1)];
        lanes[1].right_neighbours = vec![LaneId(0)];
        lanes[1].successors = vec![LaneId(2), LaneId(3)];
        lanes[2].successors = vec![LaneId(4)];
        lanes[3].successors = vec![LaneId(5)];
        Map::new(MapData { id: "junction".into(), lanes, crosswalks: vec![], stop_lines: vec![], ..Default::default() })
    }

    /// Positions and headings every metre along `pts`.
    fn drive(pts: &[Point]) -> Vec<(Point, f64)> {
        let path = crate::geometry::Path::new(pts.to_vec());
        let n = path.length().floor() as usize;
        (0..n)
            .map(|s| {
                let p = path.pose_at(s as f64, 0);
                (p.position, p.heading)
            })
            .collect()
    }

    #[test]
    fn a_lane_change_then_a_left_turn_is_matched_lane_by_lane() {
        let map = junction();
        let mut pts =
            vec![Point::new(-90.0, 0.0), Point::new(-50.0, 0.0), Point::new(-30.0, 3.5), Point::new(0.0, 3.5)];
        pts.extend((1..=18).map(|k| {
            let th = std::f64::consts::FRAC_PI_2 * k as f64 / 18.0;
            Point::new(13.5 * th.sin(), 17.0 - 13.5 * th.cos())
        }));
        pts.push(Point::new(13.5, 80.0));
        let poses = drive(&pts);
        assert_eq!(match_path(&map, &poses), vec![LaneId(0), LaneId(1), LaneId(3), LaneId(5)]);
        // Straight on at the same junction takes the other connector.
        let straight = drive(&[Point::new(-90.0, 3.5), Point::new(100.0, 3.5)]);
        assert_eq!(match_path(&map, &straight), vec![LaneId(1), LaneId(2), LaneId(4)]);
    }

    #[test]
    fn coverage_counts_the_frames_a_route_explains() {
        let map = std::sync::Arc::new(junction());
        let poses = drive(&[Point::new(-90.0, 3.5), Point::new(100.0, 3.5)]);
        let frames = poses
            .iter()
            .map(|&(p, yaw)| crate::model::Frame {
                timestamp_s: 0.0,
                ego: crate::model::EgoState { position: p, yaw_rad: yaw, speed_mps: 10.0 },
                agents: vec![],
                traffic_lights: vec![],
            })
            .collect();
        let scene = Scene {
            id: "s".into(),
            origin: crate::model::SceneOrigin::Log { dataset: "test".into(), file: "t".into() },
            dt_s: 0.1,
            ego_extent: crate::model::Extent { length_m: 4.87, width_m: 1.85 },
            ego_track_id: None,
            map,
            frames,
            columns: Default::default(),
            route: Default::default(),
            paths: Default::default(),
        };
        assert_eq!(coverage(&scene, scene.route()), 1.0);
        assert!(coverage(&scene, &[LaneId(1)]) < 0.6, "the first lane alone explains about half");
        assert_eq!(coverage(&scene, &[LaneId(0)]), 0.0, "3.5 m off");
    }
}
