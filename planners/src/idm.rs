//! The `idm` baseline: follow the route ([`EgoView::route`]: the lanes the logged ego drives
//! through) — its lane among those the ego is on, its successor at a junction, its neighbour
//! where the route changes lanes — or, where no route is given (`--route off`) or the ego is off
//! it, the lane the ego is on and straight on at junctions; keep a distance to whatever is ahead
//! on that path with the Intelligent Driver Model, slowing ahead of slower lanes (turns); stop
//! at the end of a lane whose light is red (or yellow, when it can stop comfortably), halt at a
//! stop sign, and at stop and yield lines wait for a gap in the traffic with priority.

use harness::kinematics::{to_local, Action};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use rayon::prelude::*;
use scenarios::geometry::{point_in_polygon, point_polyline_distance, wrap_angle, Path, Point};
use scenarios::{AgentKind, LaneId, LightState, Map, TrafficControl};

/// How far back in the ego's history a halt at a stop sign is remembered (frames).
const STOP_MEMORY_FRAMES: usize = 300;
/// The time gap to priority traffic the ego accepts at a stop or yield line, s (the
/// generated world's drivers accept 5.5–8 s).
const GAP_ACCEPT_S: f64 = 6.0;
/// How far ahead of the ego's front crosswalks are looked for, m.
const CROSSWALK_LOOKAHEAD_M: f64 = 40.0;
/// The firmest braking the ego plans with, m/s² (what decides whether it can still stop
/// before a line, and the floor of its acceleration).
const FIRM_BRAKE_MPS2: f64 = 6.0;
/// Points at which priority traffic is predicted within [`GAP_ACCEPT_S`].
const GAP_STEPS: usize = 12;

/// Parameters of the IDM baseline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdmParams {
    /// Desired speed where the lane has no limit, m/s.
    pub default_speed_mps: f64,
    /// Time headway, s.
    pub headway_s: f64,
    /// Standstill gap, m.
    pub min_gap_m: f64,
    /// Largest acceleration, m/s².
    pub accel_mps2: f64,
    /// Comfortable braking, m/s².
    pub brake_mps2: f64,
    /// How far ahead the path is followed, m.
    pub horizon_m: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        IdmParams {
            default_speed_mps: 12.0,
            headway_s: 1.5,
            min_gap_m: 2.0,
            accel_mps2: 1.5,
            brake_mps2: 2.0,
            horizon_m: 80.0,
        }
    }
}

/// Lane following with the Intelligent Driver Model.
#[derive(Clone, Debug)]
pub struct IdmPlanner {
    params: IdmParams,
}

impl IdmPlanner {
    /// A planner with `params`.
    pub fn new(params: IdmParams) -> Self {
        IdmPlanner { params }
    }

    fn idm(&self, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
        let p = &self.params;
        let free = 1.0 - (v / v0.max(0.1)).powi(4);
        let inter = leader.map_or(0.0, |(gap, vl)| {
            let s_star =
                p.min_gap_m + (v * p.headway_s + v * (v - vl) / (2.0 * (p.accel_mps2 * p.brake_mps2).sqrt())).max(0.0);
            (s_star / gap.max(0.1)).powi(2)
        });
        p.accel_mps2 * (free - inter)
    }

    /// The speed to aim for now: the limit of the lane the ego is on, lowered ahead of slower
    /// lanes (turns) so that braking at `brake_mps2` reaches their limit at their start
    /// (`ends[k]`: the distance from the ego to the end of `lanes[k]`).
    fn desired_speed(&self, map: &Map, lanes: &[LaneId], ends: &[f64]) -> f64 {
        let limit = |l: LaneId| map.lane(l).speed_limit_mps.unwrap_or(self.params.default_speed_mps);
        let mut v0 = limit(lanes[0]);
        for (l, dist) in lanes[1..].iter().zip(ends) {
            let vl = limit(*l);
            v0 = v0.min((vl * vl + 2.0 * self.params.brake_mps2 * dist.max(0.0)).sqrt());
        }
        v0
    }

    /// Whether the ego has come to a halt at the end of stop-controlled `lane` (below 0.3 m/s,
    /// its centre within half its length plus 4 m of the stop line) in the last
    /// [`STOP_MEMORY_FRAMES`] frames of its history.
    fn halted_at(&self, view: &EgoView<'_>, lane: &scenarios::Lane) -> bool {
        let line = *lane.centerline.last().expect("a lane has points");
        let reach = 0.5 * view.ego_extent().length_m + 4.0;
        view.ego_history()
            .iter()
            .rev()
            .take(STOP_MEMORY_FRAMES)
            .any(|p| p.speed_mps < 0.3 && p.position.distance(line) < reach)
    }

    /// Whether a road user with priority would meet the ego on junction lane `connector` too
    /// soon: a moving vehicle (or an agent already on the connector) that, at constant
    /// velocity, comes within reach of the connector's centerline within the gap the ego
    /// accepts. Users on the ego's own path behind it (its queue) or ahead of it (its leader,
    /// kept by the car-following law) are not counted.
    fn priority_traffic(&self, view: &EgoView<'_>, map: &Map, connector: LaneId, path: &Path, s_ego: f64) -> bool {
        let conn = Path::new(map.lane(connector).centerline.clone());
        let ego_half_w = 0.5 * view.ego_extent().width_m;
        view.agents().iter().any(|a| {
            let (s, d) = path.project(a.centroid);
            let along = a.velocity_mps.dot(Point::from_heading(path.pose_at(s, 0).heading));
            if d < ego_half_w + 0.5 * a.extent.width_m && (s <= s_ego || along > 0.5 * a.velocity_mps.norm()) {
                return false;
            }
            let reach = ego_half_w + 0.5 * a.extent.width_m + 1.0;
            let speed = a.velocity_mps.norm();
            if speed < 1.0 {
                // Standing still: in the way only where it stands on the connector.
                return a.kind.is_vehicle() && conn.project(a.centroid).1 < reach;
            }
            (0..=GAP_STEPS).any(|i| {
                let t = i as f64 * GAP_ACCEPT_S / GAP_STEPS as f64;
                conn.project(a.centroid + a.velocity_mps * t).1 < reach
            })
        })
    }

    fn plan_one(&self, view: &EgoView<'_>) -> Plan {
        let ego = *view.ego();
        let map = view.map();
        let v = ego.speed_mps.max(0.0);
        let route = view.route();
        let Some(lane) = route_lane(map, route, ego.position, ego.yaw_rad)
            .or_else(|| map.aligned_lane(ego.position, ego.yaw_rad, 3.5))
        else {
            // Off the map: brake gently to a stop, keeping the heading.
            return Plan::Action(Action {
                yaw_rate_radps: 0.0,
                accel_mps2: if v > 0.0 { -self.params.brake_mps2 } else { 0.0 },
            });
        };
        let lane = lane_change_target(map, route, lane);
        let (path, lanes) = path_ahead(map, lane, route, ego.position, self.params.horizon_m);
        let (s_ego, _) = path.project(ego.position);
        // Pure pursuit towards a point a little ahead on the path.
        let look = (v * 1.2).clamp(5.0, 20.0);
        let target = path.pose_at(s_ego + look, 0).position;
        let local = to_local(&ego, target, 0.0);
        let d2 = local.x * local.x + local.y * local.y;
        let curvature = if d2 > 1e-6 { 2.0 * local.y / d2 } else { 0.0 };
        let yaw_rate = v.max(1.0) * curvature;
        // Longitudinal: the nearest thing ahead on the path.
        let half_len = 0.5 * view.ego_extent().length_m;
        let half_w = 0.5 * view.ego_extent().width_m;
        let heading = path.pose_at(s_ego, 0).heading;
        let mut leader: Option<(f64, f64)> = None;
        for a in view.agents() {
            let (s, d) = path.project(a.centroid);
            if s <= s_ego || d > half_w + 0.5 * a.extent.width_m + 0.4 || s >= path.length() - 0.5 {
                continue;
            }
            let gap = s - s_ego - half_len - 0.5 * a.extent.length_m;
            let along = a.velocity_mps.dot(Point::from_heading(heading));
            if leader.is_none_or(|(g, _)| gap < g) {
                leader = Some((gap, along.max(0.0)));
            }
        }
        // The distance from the ego to the end of each lane of the path.
        let ends: Vec<f64> = lanes
            .iter()
            .enumerate()
            .scan(0.0, |end, (k, l)| {
                let lane_path = Path::new(map.lane(*l).centerline.clone());
                *end +=
                    if k == 0 { lane_path.length() - lane_path.project(ego.position).0 } else { lane_path.length() };
                Some(*end)
            })
            .collect();
        let v0 = self.desired_speed(map, &lanes, &ends);
        let mut accel = self.idm(v, v0, leader);
        // A crosswalk ahead with someone walking on it: stop before it.
        if let Some(at) = busy_crosswalk_ahead(view, &path, s_ego + half_len) {
            let gap = at - s_ego - half_len - 1.0;
            if gap > v * v / (2.0 * FIRM_BRAKE_MPS2) - 0.5 {
                accel = accel.min(self.idm(v, v0, Some((gap, 0.0))));
            }
        }
        // Junction entry: stop at the end of a lane ahead whose light is red, whose stop sign
        // the ego has not yet halted at, or whose priority traffic leaves no gap.
        for (k, (l, end)) in lanes.iter().zip(&ends).enumerate() {
            let ln = map.lane(*l);
            let gap = end - half_len - 1.0;
            let stop = match ln.traffic_control {
                TrafficControl::None => false,
                TrafficControl::Signal => match view.traffic_lights().iter().find(|t| t.lane == *l).map(|t| t.state) {
                    Some(LightState::Red) => gap > -0.5,
                    Some(LightState::Yellow) => gap > v * v / (2.0 * 3.0),
                    _ => false,
                },
                TrafficControl::Stop | TrafficControl::Yield => {
                    // Past the point where a firm stop is possible, the ego is committed.
                    let committed = gap < v * v / (2.0 * FIRM_BRAKE_MPS2) - 0.5;
                    let must_halt = ln.traffic_control == TrafficControl::Stop && !self.halted_at(view, ln);
                    !committed
                        && gap > -0.5
                        && (must_halt
                            || lanes.get(k + 1).is_some_and(|c| self.priority_traffic(view, map, *c, &path, s_ego)))
                }
            };
            if stop {
                accel = accel.min(self.idm(v, v0, Some((gap, 0.0))));
                break;
            }
            if *end > self.params.horizon_m {
                break;
            }
        }
        Plan::Action(Action { yaw_rate_radps: yaw_rate, accel_mps2: accel.max(-FIRM_BRAKE_MPS2) })
    }
}

/// Where the path first enters a crosswalk with a moving pedestrian on it (or within 1 m of
/// it), within [`CROSSWALK_LOOKAHEAD_M`] of `from` (the ego's front), as arc length; the path
/// is sampled every half metre.
fn busy_crosswalk_ahead(view: &EgoView<'_>, path: &Path, from: f64) -> Option<f64> {
    let walkers: Vec<Point> = view
        .agents()
        .iter()
        .filter(|a| a.kind == AgentKind::Pedestrian && a.velocity_mps.norm() > 0.3)
        .map(|a| a.centroid)
        .collect();
    if walkers.is_empty() {
        return None;
    }
    let busy: Vec<&[Point]> = view
        .map()
        .crosswalks()
        .iter()
        .map(|c| c.polygon.as_slice())
        .filter(|poly| walkers.iter().any(|w| point_in_polygon(*w, poly) || point_polyline_distance(*w, poly) < 1.0))
        .collect();
    let end = (from + CROSSWALK_LOOKAHEAD_M).min(path.length());
    let mut s = from.max(0.0);
    while !busy.is_empty() && s <= end {
        let p = path.pose_at(s, 0).position;
        if busy.iter().any(|poly| point_in_polygon(p, poly)) {
            return Some(s);
        }
        s += 0.5;
    }
    None
}

/// The route lane a vehicle at `p` heading `yaw_rad` is on: the nearest lane of `route` within
/// 3.5 m whose direction is within 45° of the heading (at a junction, where the connectors of
/// every turn start together, the one the route takes).
fn route_lane(map: &Map, route: &[LaneId], p: Point, yaw_rad: f64) -> Option<LaneId> {
    if route.is_empty() {
        return None;
    }
    map.nearest_lanes(p, 3.5, 16).into_iter().map(|(id, _)| id).find(|id| {
        route.contains(id)
            && wrap_angle(map.nearest_on_lane(*id, p).heading_rad - yaw_rad).abs() < std::f64::consts::FRAC_PI_4
    })
}

/// Where the route leaves `lane` for a neighbour (a lane change), or continues from a
/// neighbour's successor, the neighbour to drive on now; else `lane`.
fn lane_change_target(map: &Map, route: &[LaneId], lane: LaneId) -> LaneId {
    let Some(at) = route.iter().position(|l| *l == lane) else { return lane };
    let Some(&next) = route.get(at + 1) else { return lane };
    let here = map.lane(lane);
    if here.successors.contains(&next) {
        return lane;
    }
    let neighbours = here.left_neighbours.iter().chain(&here.right_neighbours).copied();
    neighbours
        .clone()
        .find(|n| *n == next)
        .or_else(|| neighbours.clone().find(|n| map.lane(*n).successors.contains(&next)))
        .unwrap_or(lane)
}

/// The centerline from `lane` onwards for about `horizon` metres past `from`, with the lanes it
/// passes through: at each lane end the successor the route takes after it, else the
/// straightest.
fn path_ahead(map: &Map, lane: LaneId, route: &[LaneId], from: Point, horizon: f64) -> (Path, Vec<LaneId>) {
    let mut pts: Vec<Point> = map.lane(lane).centerline.clone();
    let mut lanes = vec![lane];
    let first = Path::new(pts.clone());
    let mut length = first.length() - first.project(from).0;
    let mut cur = lane;
    while length < horizon && lanes.len() < 6 {
        let here = &map.lane(cur).centerline;
        let h = (here[here.len() - 1] - here[here.len() - 2]).heading();
        let on_route = route
            .iter()
            .position(|l| *l == cur)
            .and_then(|at| route[at + 1..].iter().take(2).copied().find(|r| map.lane(cur).successors.contains(r)));
        let straightest = map.lane(cur).successors.iter().copied().min_by(|a, b| {
            let turn = |id: &LaneId| {
                let c = &map.lane(*id).centerline;
                wrap_angle((c[c.len() - 1] - c[c.len() - 2]).heading() - h).abs()
            };
            turn(a).total_cmp(&turn(b)).then(a.cmp(b))
        });
        let Some(next) = on_route.or(straightest) else { break };
        let c = &map.lane(next).centerline;
        length += Path::new(c.clone()).length();
        pts.extend(c.iter().skip(1).copied());
        lanes.push(next);
        cur = next;
    }
    pts.dedup_by(|a, b| a.distance(*b) < 1e-6);
    if pts.len() < 2 {
        pts.push(pts[0] + Point::new(1e-3, 0.0));
    }
    (Path::new(pts), lanes)
}

impl Planner for IdmPlanner {
    fn name(&self) -> &str {
        "idm"
    }
    fn deterministic(&self) -> bool {
        true
    }
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Ok(views.par_iter().map(|v| self.plan_one(v)).collect())
    }
}
