//! The `idm` baseline: follow the route ([`EgoView::route`]: the lanes the logged ego drives
//! through) — its lane among those the ego is on, its successor at a junction, its neighbour
//! where the route changes lanes — or, where no route is given (`--route off`) or the ego is off
//! it, the lane the ego is on and straight on at junctions; keep a distance to whatever is ahead
//! on that path with the Intelligent Driver Model, and stop at the end of a lane whose light is
//! red (or yellow, when it can stop comfortably).

use harness::kinematics::{to_local, Action};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use rayon::prelude::*;
use scenarios::geometry::{wrap_angle, Path, Point};
use scenarios::{LaneId, LightState, Map, TrafficControl};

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
        let v0 = map.lane(lane).speed_limit_mps.unwrap_or(self.params.default_speed_mps);
        let mut accel = self.idm(v, v0, leader);
        // Red lights: stop at the end of a controlled lane ahead.
        let mut end = 0.0;
        for (k, l) in lanes.iter().enumerate() {
            let ln = map.lane(*l);
            let lane_path = Path::new(ln.centerline.clone());
            let len = lane_path.length();
            end += if k == 0 { len - lane_path.project(ego.position).0 } else { len };
            if ln.traffic_control != TrafficControl::Signal {
                continue;
            }
            let gap = end - half_len - 1.0;
            let stop = match view.traffic_lights().iter().find(|t| t.lane == *l).map(|t| t.state) {
                Some(LightState::Red) => gap > -0.5,
                Some(LightState::Yellow) => gap > v * v / (2.0 * 3.0),
                _ => false,
            };
            if stop {
                accel = accel.min(self.idm(v, v0, Some((gap, 0.0))));
                break;
            }
        }
        Plan::Action(Action { yaw_rate_radps: yaw_rate, accel_mps2: accel.max(-6.0) })
    }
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
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Ok(views.par_iter().map(|v| self.plan_one(v)).collect())
    }
}
