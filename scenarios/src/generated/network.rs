//! Road networks of the generated world: a jittered grid of junctions (signalised, all-way stop,
//! two-way stop, T-junctions) joined by straight or curved roads of one or two lanes per
//! direction, with stub roads leading off the map where traffic enters and leaves; junction
//! connector lanes with their conflicts and priorities; crosswalks, stop lines, sidewalks and
//! parking spots.

#![allow(clippy::needless_range_loop)] // index loops over parallel tables read clearer here

use crate::geometry::{point_in_polygon, wrap_angle, Path, Point};
use crate::map::{Crosswalk, Lane, LaneId, MapData, StopLine, TrafficControl};
use crate::model::LightState;
use crate::rng::Rng;

/// Lateral room of a parking strip beside the outermost lane, m.
const PARKING_STRIP_M: f64 = 2.4;
/// Kerb offset when a road side has no parking, m.
const NO_PARKING_KERB_M: f64 = 0.3;
/// Width of a crosswalk along the road, m.
const CROSSWALK_WIDTH_M: f64 = 3.0;
/// Distance from a sidewalk's centre to the kerb, m.
const SIDEWALK_OFFSET_M: f64 = 1.5;
/// Lateral acceleration drivers accept in turns, m/s².
const TURN_LATERAL_ACCEL_MPS2: f64 = 2.2;
/// Length of the stub roads that lead off the map, m.
const STUB_LENGTH_M: f64 = 115.0;

/// A turn through a junction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Movement {
    Straight,
    Left,
    Right,
}

/// How a junction is controlled.
#[derive(Clone, Debug)]
pub(crate) enum Control {
    /// The end of a stub road: traffic enters or leaves the map here.
    Terminal,
    /// Traffic lights with a fixed-time plan.
    Signal(SignalPlan),
    /// Every approach stops, then goes first come, first served.
    AllWayStop,
    /// Minor approaches stop and yield to the major road (arms listed).
    TwoWayStop { major: Vec<usize> },
}

/// A fixed-time signal plan: phases of arms that are green together, each followed by yellow
/// and an all-red clearance.
#[derive(Clone, Debug)]
pub(crate) struct SignalPlan {
    pub phases: Vec<Vec<usize>>,
    pub green_s: Vec<f64>,
    pub yellow_s: f64,
    pub all_red_s: f64,
    pub offset_s: f64,
}

impl SignalPlan {
    fn phase_len(&self, p: usize) -> f64 {
        self.green_s[p] + self.yellow_s + self.all_red_s
    }
    fn cycle(&self) -> f64 {
        (0..self.phases.len()).map(|p| self.phase_len(p)).sum()
    }
    /// Phase index and time into it at `t`.
    fn locate(&self, t: f64) -> (usize, f64) {
        let mut x = (t + self.offset_s).rem_euclid(self.cycle());
        for p in 0..self.phases.len() {
            if x < self.phase_len(p) {
                return (p, x);
            }
            x -= self.phase_len(p);
        }
        (self.phases.len() - 1, 0.0)
    }
    /// Light shown to approach `arm` at time `t`.
    pub fn light(&self, arm: usize, t: f64) -> LightState {
        let (p, x) = self.locate(t);
        if !self.phases[p].contains(&arm) {
            return LightState::Red;
        }
        if x < self.green_s[p] {
            LightState::Green
        } else if x < self.green_s[p] + self.yellow_s {
            LightState::Yellow
        } else {
            LightState::Red
        }
    }
    /// Seconds from `t` until `arm` next shows green (0 when green now).
    pub fn time_to_green(&self, arm: usize, t: f64) -> f64 {
        if self.light(arm, t) == LightState::Green {
            return 0.0;
        }
        let (p, x) = self.locate(t);
        let mut wait = self.phase_len(p) - x;
        for k in 1..=self.phases.len() {
            let q = (p + k) % self.phases.len();
            if self.phases[q].contains(&arm) {
                return wait;
            }
            wait += self.phase_len(q);
        }
        f64::INFINITY
    }
}

/// One arm of a junction: a road end.
#[derive(Clone, Debug)]
pub(crate) struct Arm {
    pub road: usize,
    /// The junction is the road's start node.
    pub at_start: bool,
    /// Heading of the road leaving the junction, rad.
    pub heading_out: f64,
}

/// A junction or a terminal.
#[derive(Clone, Debug)]
pub(crate) struct Node {
    pub pos: Point,
    pub arms: Vec<Arm>,
    pub control: Control,
    /// Distance from the node centre to the stop lines, m.
    pub setback: f64,
}

/// A road between two nodes.
#[derive(Clone, Debug)]
pub(crate) struct Road {
    pub a: usize,
    pub b: usize,
    pub lanes_per_dir: usize,
    pub speed_limit: f64,
    pub centre: Path,
    /// Parking strips on the left / right of the a→b direction.
    pub parking: [bool; 2],
    /// Lanes a→b and b→a, innermost first.
    pub lanes: [Vec<u32>; 2],
}

impl Road {
    fn kerb(&self, side_right: bool, lane_w: f64) -> f64 {
        let park = self.parking[side_right as usize];
        self.lanes_per_dir as f64 * lane_w + if park { PARKING_STRIP_M } else { NO_PARKING_KERB_M }
    }
    /// Point at arc length `s` from node a, shifted `offset` to the left of a→b.
    fn offset_point(&self, s: f64) -> (Point, Point) {
        let pose = self.centre.pose_at(s, 0);
        (pose.position, Point::from_heading(pose.heading).perp_left())
    }
}

/// What a lane is, for the traffic model.
#[derive(Clone, Debug)]
pub(crate) enum Role {
    Road,
    Connector { from_arm: usize, movement: Movement },
}

/// A lane with what the traffic model needs beyond the map.
#[derive(Clone, Debug)]
pub(crate) struct SimLane {
    pub path: Path,
    pub role: Role,
    pub speed_limit: f64,
    /// Junction the lane ends at (road lanes), with the arm it arrives by.
    pub end_node: Option<(usize, usize)>,
    /// The lane ends at a terminal: vehicles leave the map at its end.
    pub exits_map: bool,
    /// Connectors: other connectors of the junction that cross or merge with this one.
    pub conflicts: Vec<u32>,
    /// Connectors: the subset of `conflicts` that has priority over this one.
    pub yields_to: Vec<u32>,
    /// Connectors: crosswalks crossed, with the arc lengths where the path enters and leaves.
    pub crossings: Vec<(usize, f64, f64)>,
    /// Road lanes: connectors leaving the lane's end.
    pub connectors: Vec<u32>,
    /// Road lanes: the parallel lanes to the left and right (same direction).
    pub left: Option<u32>,
    pub right: Option<u32>,
    pub control: TrafficControl,
    /// Connectors: the road lane it leads into.
    pub exit: Option<u32>,
}

/// A walkable leg between two sidewalk end points.
#[derive(Clone, Debug)]
pub(crate) struct PedLeg {
    pub ends: [usize; 2],
    pub path: Path,
    /// Crosswalk crossed by the leg, with its junction and the arm it spans.
    pub crossing: Option<(usize, usize, usize)>,
}

/// A parking spot: where a parked car stands.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ParkingSpot {
    pub pos: Point,
    pub yaw: f64,
}

/// A generated road network, as map data plus the traffic model's view of it.
pub(crate) struct Network {
    pub lane_w: f64,
    pub nodes: Vec<Node>,
    pub roads: Vec<Road>,
    pub lanes: Vec<SimLane>,
    pub crosswalks: Vec<Crosswalk>,
    /// Crosswalk of each (node, arm).
    pub crosswalk_of: Vec<Vec<Option<usize>>>,
    pub stop_lines: Vec<StopLine>,
    pub legs: Vec<PedLeg>,
    /// Legs at each sidewalk end point.
    pub legs_at: Vec<Vec<usize>>,
    pub parking: Vec<ParkingSpot>,
    /// Lanes that start at a terminal.
    pub entry_lanes: Vec<u32>,
}

impl Network {
    /// Light of a signal-controlled lane at `t`; `None` for lanes without a light.
    pub fn light(&self, lane: u32, t: f64) -> Option<LightState> {
        let (node, arm) = self.lanes[lane as usize].end_node?;
        match &self.nodes[node].control {
            Control::Signal(plan) => Some(plan.light(arm, t)),
            _ => None,
        }
    }

    /// The map data of the network.
    pub fn map_data(&self, id: String) -> MapData {
        let lane_w = self.lane_w;
        let mut lanes: Vec<Lane> = Vec::with_capacity(self.lanes.len());
        for (i, l) in self.lanes.iter().enumerate() {
            let pts = l.path.points().to_vec();
            let (left_boundary, right_boundary) = offset_both(&pts, 0.5 * lane_w);
            lanes.push(Lane {
                id: LaneId(i as u32),
                source_id: String::new(),
                centerline: pts,
                left_boundary,
                right_boundary,
                successors: vec![],
                predecessors: vec![],
                left_neighbours: l.left.map(LaneId).into_iter().collect(),
                right_neighbours: l.right.map(LaneId).into_iter().collect(),
                traffic_control: l.control,
                in_junction: matches!(l.role, Role::Connector { .. }),
                speed_limit_mps: Some(l.speed_limit),
            });
        }
        for (i, l) in self.lanes.iter().enumerate() {
            let succ: Vec<u32> = match l.role {
                Role::Road => l.connectors.clone(),
                Role::Connector { .. } => vec![self.connector_exit(i as u32)],
            };
            for s in succ {
                lanes[i].successors.push(LaneId(s));
                lanes[s as usize].predecessors.push(LaneId(i as u32));
            }
        }
        for l in &mut lanes {
            l.predecessors.sort();
        }
        MapData {
            id,
            lanes,
            crosswalks: self.crosswalks.clone(),
            stop_lines: self.stop_lines.clone(),
            drivable_areas: self.drivable_areas(),
            road_edges: vec![],
        }
    }

    /// The drivable surface as polygons: each road's carriageway from kerb to kerb (parking
    /// strips included) between the junction boxes at its ends, then each junction's box, the
    /// kerb corners of its arms at the setback, in order round the junction.
    fn drivable_areas(&self) -> Vec<Vec<Point>> {
        let lane_w = self.lane_w;
        let mut areas = Vec::new();
        for road in &self.roads {
            let len = road.centre.length();
            let (s0, s1) = (self.nodes[road.a].setback, len - self.nodes[road.b].setback);
            if s1 <= s0 {
                continue;
            }
            let (kl, kr) = (road.kerb(false, lane_w), road.kerb(true, lane_w));
            let steps = ((s1 - s0) / 2.0).ceil().max(1.0) as usize;
            let (mut left, mut right) = (Vec::with_capacity(steps + 1), Vec::with_capacity(steps + 1));
            for k in 0..=steps {
                let (c, l) = road.offset_point(s0 + (s1 - s0) * k as f64 / steps as f64);
                left.push(c + l * kl);
                right.push(c - l * kr);
            }
            left.extend(right.into_iter().rev());
            areas.push(left);
        }
        for node in self.nodes.iter().filter(|n| !matches!(n.control, Control::Terminal)) {
            let mut corners: Vec<Point> = Vec::new();
            for arm in &node.arms {
                let road = &self.roads[arm.road];
                let s = if arm.at_start { node.setback } else { road.centre.length() - node.setback };
                let (c, l) = road.offset_point(s);
                corners.push(c + l * road.kerb(false, lane_w));
                corners.push(c - l * road.kerb(true, lane_w));
            }
            let angle = |p: &Point| (*p - node.pos).heading();
            corners.sort_by(|a, b| angle(a).total_cmp(&angle(b)));
            if corners.len() >= 3 {
                areas.push(corners);
            }
        }
        areas
    }

    /// The road lane a connector leads into.
    pub fn connector_exit(&self, c: u32) -> u32 {
        self.lanes[c as usize].exit.unwrap_or_else(|| panic!("lane {c} is not a connector"))
    }
}

fn offset_polyline(pts: &[Point], left: f64) -> Vec<Point> {
    let n = pts.len();
    (0..n)
        .map(|i| {
            let a = pts[i.saturating_sub(1)];
            let b = pts[(i + 1).min(n - 1)];
            let dir = b - a;
            let len = dir.norm().max(1e-9);
            pts[i] + dir.perp_left() * (left / len)
        })
        .collect()
}

fn offset_both(pts: &[Point], half: f64) -> (Vec<Point>, Vec<Point>) {
    (offset_polyline(pts, half), offset_polyline(pts, -half))
}

fn bezier3(p0: Point, p1: Point, p2: Point, p3: Point, n: usize) -> Vec<Point> {
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let u = 1.0 - t;
            p0 * (u * u * u) + p1 * (3.0 * u * u * t) + p2 * (3.0 * u * t * t) + p3 * (t * t * t)
        })
        .collect()
}

fn resample(path: &Path, from: f64, to: f64, step: f64) -> Vec<(f64, Point, Point)> {
    let n = ((to - from) / step).ceil().max(1.0) as usize;
    let mut hint = 0;
    (0..=n)
        .map(|i| {
            let s = from + (to - from) * i as f64 / n as f64;
            let pose = path.pose_at(s, hint);
            hint = pose.segment;
            (s, pose.position, Point::from_heading(pose.heading).perp_left())
        })
        .collect()
}

/// Builds the network for a map seed.
pub(crate) fn build(rng: &mut Rng) -> Network {
    let lane_w = rng.uniform(3.3, 3.7);
    let nx = 3;
    let ny = 2 + rng.below(2);
    let sx = rng.uniform(110.0, 160.0);
    let sy = rng.uniform(110.0, 160.0);
    let grid_id = |i: usize, j: usize| j * nx + i;
    let mut nodes: Vec<Node> = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let pos = Point::new(i as f64 * sx + rng.uniform(-8.0, 8.0), j as f64 * sy + rng.uniform(-8.0, 8.0));
            nodes.push(Node { pos, arms: vec![], control: Control::AllWayStop, setback: 0.0 });
        }
    }
    // Edges: grid adjacencies and stubs off the boundary.
    let mut edges: Vec<(usize, usize)> = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            if i + 1 < nx {
                edges.push((grid_id(i, j), grid_id(i + 1, j)));
            }
            if j + 1 < ny {
                edges.push((grid_id(i, j), grid_id(i, j + 1)));
            }
        }
    }
    let mut stubs: Vec<(usize, Point)> = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let id = grid_id(i, j);
            let dirs: [(bool, Point); 4] = [
                (i == 0, Point::new(-1.0, 0.0)),
                (i + 1 == nx, Point::new(1.0, 0.0)),
                (j == 0, Point::new(0.0, -1.0)),
                (j + 1 == ny, Point::new(0.0, 1.0)),
            ];
            for (on_edge, d) in dirs {
                if on_edge {
                    stubs.push((id, d));
                }
            }
        }
    }
    let mut degree = vec![0usize; nodes.len()];
    for &(a, b) in &edges {
        degree[a] += 1;
        degree[b] += 1;
    }
    // Keep stubs so that every junction has 3 or 4 arms; drop some to make T-junctions.
    let mut kept_stubs = Vec::new();
    for (k, &(n, d)) in stubs.iter().enumerate() {
        let remaining_after: usize = stubs[k + 1..].iter().filter(|s| s.0 == n).count();
        let need = degree[n] + remaining_after < 3;
        if need || rng.chance(0.72) {
            degree[n] += 1;
            kept_stubs.push((n, d));
        }
    }
    // Drop an inner edge now and then where both ends keep three arms.
    let mut kept_edges = Vec::new();
    for &(a, b) in &edges {
        if degree[a] > 3 && degree[b] > 3 && rng.chance(0.12) {
            degree[a] -= 1;
            degree[b] -= 1;
        } else {
            kept_edges.push((a, b));
        }
    }
    for (n, d) in kept_stubs {
        let len = STUB_LENGTH_M + rng.uniform(-10.0, 15.0);
        let pos = nodes[n].pos + (d + d.perp_left() * rng.uniform(-0.12, 0.12)) * len;
        nodes.push(Node { pos, arms: vec![], control: Control::Terminal, setback: 0.0 });
        kept_edges.push((n, nodes.len() - 1));
    }

    // Roads with their geometry.
    let mut roads: Vec<Road> = Vec::new();
    for &(a, b) in &kept_edges {
        let (pa, pb) = (nodes[a].pos, nodes[b].pos);
        let d = pb - pa;
        let curved = rng.chance(0.35);
        let bend = if curved { rng.uniform(0.1, 0.2) * if rng.chance(0.5) { 1.0 } else { -1.0 } } else { 0.0 };
        let ctrl = pa + d * 0.5 + d.perp_left() * bend;
        let n = (d.norm() / 2.0).ceil() as usize;
        let pts: Vec<Point> = (0..=n)
            .map(|i| {
                let t = i as f64 / n as f64;
                let u = 1.0 - t;
                pa * (u * u) + ctrl * (2.0 * u * t) + pb * (t * t)
            })
            .collect();
        roads.push(Road {
            a,
            b,
            lanes_per_dir: if rng.chance(0.5) { 2 } else { 1 },
            speed_limit: rng.uniform(11.0, 15.0),
            centre: Path::new(pts),
            parking: [rng.chance(0.7), rng.chance(0.7)],
            lanes: [vec![], vec![]],
        });
    }
    for (r, road) in roads.iter().enumerate() {
        let len = road.centre.length();
        let ha = road.centre.pose_at(0.0, 0).heading;
        let hb = road.centre.pose_at(len, usize::MAX).heading;
        nodes[road.a].arms.push(Arm { road: r, at_start: true, heading_out: ha });
        nodes[road.b].arms.push(Arm { road: r, at_start: false, heading_out: wrap_angle(hb + std::f64::consts::PI) });
    }
    for node in &mut nodes {
        node.arms.sort_by(|x, y| x.heading_out.total_cmp(&y.heading_out));
        if matches!(node.control, Control::Terminal) {
            continue;
        }
        let widest = node
            .arms
            .iter()
            .map(|arm| {
                let r = &roads[arm.road];
                r.kerb(false, lane_w).max(r.kerb(true, lane_w)) + 2.0 * SIDEWALK_OFFSET_M
            })
            .fold(0.0, f64::max);
        node.setback = widest * 1.12 + CROSSWALK_WIDTH_M + 2.0;
    }
    // Junction control.
    let mut signals = 0;
    let junctions: Vec<usize> = (0..nodes.len()).filter(|&n| !matches!(nodes[n].control, Control::Terminal)).collect();
    for (k, &n) in junctions.iter().enumerate() {
        let arms = nodes[n].arms.len();
        let left_to_assign = junctions.len() - k;
        let want_signal = if signals < 2 && left_to_assign <= 2 - signals {
            true
        } else if arms == 4 {
            rng.chance(0.75)
        } else {
            rng.chance(0.45)
        };
        nodes[n].control = if want_signal {
            signals += 1;
            Control::Signal(signal_plan(&nodes[n].arms, rng))
        } else if arms == 4 && rng.chance(0.2) {
            Control::AllWayStop
        } else {
            Control::TwoWayStop { major: through_pair(&nodes[n].arms, rng) }
        };
    }

    let mut net = Network {
        lane_w,
        nodes,
        roads,
        lanes: vec![],
        crosswalks: vec![],
        crosswalk_of: vec![],
        stop_lines: vec![],
        legs: vec![],
        legs_at: vec![],
        parking: vec![],
        entry_lanes: vec![],
    };
    build_road_lanes(&mut net);
    build_crosswalks(&mut net);
    build_connectors(&mut net);
    build_sidewalks(&mut net);
    build_parking(&mut net, rng);
    net
}

/// Pairs of roughly opposite arms share a phase; a lone arm gets its own.
fn signal_plan(arms: &[Arm], rng: &mut Rng) -> SignalPlan {
    let major = through_pair(arms, rng);
    let rest: Vec<usize> = (0..arms.len()).filter(|a| !major.contains(a)).collect();
    let phases = vec![major, rest];
    SignalPlan {
        green_s: vec![rng.uniform(20.0, 32.0), rng.uniform(12.0, 20.0)],
        phases,
        yellow_s: 4.0,
        all_red_s: 2.0,
        offset_s: rng.uniform(0.0, 100.0),
    }
}

/// The two arms closest to a straight line through the junction.
fn through_pair(arms: &[Arm], rng: &mut Rng) -> Vec<usize> {
    let mut best = (f64::INFINITY, 0, 1);
    let mut pairs = Vec::new();
    for i in 0..arms.len() {
        for j in i + 1..arms.len() {
            let dev = (wrap_angle(arms[i].heading_out - arms[j].heading_out).abs() - std::f64::consts::PI).abs();
            pairs.push((dev, i, j));
            if dev < best.0 {
                best = (dev, i, j);
            }
        }
    }
    // At a four-way junction both axes are nearly straight: pick one at random.
    if arms.len() == 4 && rng.chance(0.5) {
        let other: Vec<usize> = (0..4).filter(|a| *a != best.1 && *a != best.2).collect();
        return other;
    }
    vec![best.1, best.2]
}

fn build_road_lanes(net: &mut Network) {
    let lane_w = net.lane_w;
    for r in 0..net.roads.len() {
        let road = net.roads[r].clone();
        let len = road.centre.length();
        let (sa, sb) = (net.nodes[road.a].setback, net.nodes[road.b].setback);
        for forward in [true, false] {
            let samples = resample(&road.centre, sa, len - sb, 3.0);
            let mut ids = Vec::new();
            for index in 0..road.lanes_per_dir {
                let off = (index as f64 + 0.5) * lane_w;
                let mut pts: Vec<Point> = samples
                    .iter()
                    .map(|(_, p, left)| if forward { *p - *left * off } else { *p + *left * off })
                    .collect();
                if !forward {
                    pts.reverse();
                }
                let (start, end) = if forward { (road.a, road.b) } else { (road.b, road.a) };
                let end_arm = net.nodes[end].arms.iter().position(|a| a.road == r && a.at_start != forward);
                let exits_map = matches!(net.nodes[end].control, Control::Terminal);
                let control = match &net.nodes[end].control {
                    Control::Terminal => TrafficControl::None,
                    Control::Signal(_) => TrafficControl::Signal,
                    Control::AllWayStop => TrafficControl::Stop,
                    Control::TwoWayStop { major } => {
                        if major.contains(&end_arm.unwrap()) {
                            TrafficControl::None
                        } else {
                            TrafficControl::Stop
                        }
                    }
                };
                let id = net.lanes.len() as u32;
                if matches!(net.nodes[start].control, Control::Terminal) {
                    net.entry_lanes.push(id);
                }
                net.lanes.push(SimLane {
                    path: Path::new(pts),
                    role: Role::Road,
                    speed_limit: road.speed_limit,
                    end_node: if exits_map { None } else { Some((end, end_arm.unwrap())) },
                    exits_map,
                    conflicts: vec![],
                    yields_to: vec![],
                    crossings: vec![],
                    connectors: vec![],
                    left: None,
                    right: None,
                    control,
                    exit: None,
                });
                ids.push(id);
            }
            for w in ids.windows(2) {
                net.lanes[w[0] as usize].right = Some(w[1]);
                net.lanes[w[1] as usize].left = Some(w[0]);
            }
            net.roads[r].lanes[if forward { 0 } else { 1 }] = ids;
        }
    }
}

/// Crosswalk across every arm of every junction, just outside the junction box, and stop lines.
fn build_crosswalks(net: &mut Network) {
    let lane_w = net.lane_w;
    net.crosswalk_of = net.nodes.iter().map(|n| vec![None; n.arms.len()]).collect();
    for n in 0..net.nodes.len() {
        if matches!(net.nodes[n].control, Control::Terminal) {
            continue;
        }
        for (ai, arm) in net.nodes[n].arms.clone().iter().enumerate() {
            let road = &net.roads[arm.road];
            let len = road.centre.length();
            let sb = net.nodes[n].setback;
            let centre_s = if arm.at_start {
                sb - 1.0 - 0.5 * CROSSWALK_WIDTH_M
            } else {
                len - (sb - 1.0 - 0.5 * CROSSWALK_WIDTH_M)
            };
            let (c, left) = road.offset_point(centre_s);
            let along = left.perp_left() * -1.0; // a→b direction
            let (kl, kr) = (road.kerb(false, lane_w) + 0.5, road.kerb(true, lane_w) + 0.5);
            let h = along * (0.5 * CROSSWALK_WIDTH_M);
            let polygon = vec![c + left * kl - h, c - left * kr - h, c - left * kr + h, c + left * kl + h];
            net.crosswalk_of[n][ai] = Some(net.crosswalks.len());
            net.crosswalks.push(Crosswalk { polygon });
            if net.lanes_of_arm_into(n, ai).is_empty() {
                continue;
            }
            let lanes = net.lanes_of_arm_into(n, ai);
            if lanes.iter().all(|l| net.lanes[*l as usize].control == TrafficControl::None) {
                continue;
            }
            let first = net.lanes[lanes[0] as usize].path.points();
            let last = net.lanes[*lanes.last().unwrap() as usize].path.points();
            let (pa, pb) = (*first.last().unwrap(), *last.last().unwrap());
            let across = (pb - pa) * (1.0 / (pb - pa).norm().max(1e-9));
            let line = vec![pa - across * (0.5 * lane_w), pb + across * (0.5 * lane_w)];
            net.stop_lines.push(StopLine { line, lanes: lanes.iter().map(|l| LaneId(*l)).collect() });
        }
    }
}

impl Network {
    /// Road lanes arriving at node `n` by arm `arm`, innermost first.
    pub fn lanes_of_arm_into(&self, n: usize, arm: usize) -> Vec<u32> {
        let a = &self.nodes[n].arms[arm];
        // Arriving at the road's start node means travelling b→a.
        self.roads[a.road].lanes[if a.at_start { 1 } else { 0 }].clone()
    }
    /// Road lanes leaving node `n` by arm `arm`, innermost first.
    pub fn lanes_of_arm_out(&self, n: usize, arm: usize) -> Vec<u32> {
        let a = &self.nodes[n].arms[arm];
        self.roads[a.road].lanes[if a.at_start { 0 } else { 1 }].clone()
    }
}

fn build_connectors(net: &mut Network) {
    for n in 0..net.nodes.len() {
        if matches!(net.nodes[n].control, Control::Terminal) {
            continue;
        }
        let arms = net.nodes[n].arms.clone();
        let mut made: Vec<u32> = Vec::new();
        for from in 0..arms.len() {
            let ins = net.lanes_of_arm_into(n, from);
            let in_heading = wrap_angle(arms[from].heading_out + std::f64::consts::PI);
            for to in 0..arms.len() {
                if to == from {
                    continue;
                }
                let outs = net.lanes_of_arm_out(n, to);
                let delta = wrap_angle(arms[to].heading_out - in_heading);
                let movement = if delta.abs() < 0.6 {
                    Movement::Straight
                } else if delta.abs() > 2.6 {
                    continue;
                } else if delta > 0.0 {
                    Movement::Left
                } else {
                    Movement::Right
                };
                let pairs: Vec<(u32, u32)> = match movement {
                    Movement::Straight => {
                        if ins.len() == outs.len() {
                            ins.iter().copied().zip(outs.iter().copied()).collect()
                        } else if ins.len() > outs.len() {
                            ins.iter().map(|i| (*i, outs[0])).collect()
                        } else {
                            outs.iter().map(|o| (ins[0], *o)).collect()
                        }
                    }
                    Movement::Left => vec![(ins[0], outs[0])],
                    Movement::Right => vec![(*ins.last().unwrap(), *outs.last().unwrap())],
                };
                for (i, o) in pairs {
                    let a = &net.lanes[i as usize].path;
                    let b = &net.lanes[o as usize].path;
                    let p0 = *a.points().last().unwrap();
                    let h0 = a.pose_at(a.length(), usize::MAX).heading;
                    let p3 = b.points()[0];
                    let h3 = b.pose_at(0.0, 0).heading;
                    let k = p0.distance(p3) * if movement == Movement::Straight { 0.33 } else { 0.45 };
                    let pts = bezier3(p0, p0 + Point::from_heading(h0) * k, p3 - Point::from_heading(h3) * k, p3, 14);
                    let path = Path::new(pts);
                    let turn = wrap_angle(h3 - h0).abs();
                    let radius = path.length() / turn.max(1e-3);
                    let limit = (TURN_LATERAL_ACCEL_MPS2 * radius).sqrt().min(net.lanes[i as usize].speed_limit);
                    let id = net.lanes.len() as u32;
                    net.lanes.push(SimLane {
                        path,
                        role: Role::Connector { from_arm: from, movement },
                        speed_limit: limit,
                        end_node: None,
                        exits_map: false,
                        conflicts: vec![],
                        yields_to: vec![],
                        crossings: vec![],
                        connectors: vec![],
                        left: None,
                        right: None,
                        control: TrafficControl::None,
                        exit: Some(o),
                    });
                    net.lanes[i as usize].connectors.push(id);
                    made.push(id);
                }
            }
        }
        // Conflicts: paths from different source lanes that come within a car width.
        let dense: Vec<Vec<Point>> = made
            .iter()
            .map(|c| {
                let p = &net.lanes[*c as usize].path;
                resample(p, 0.0, p.length(), 1.0).into_iter().map(|(_, q, _)| q).collect()
            })
            .collect();
        let source =
            |net: &Network, c: u32| -> u32 { net.lanes.iter().position(|l| l.connectors.contains(&c)).unwrap() as u32 };
        let sources: Vec<u32> = made.iter().map(|c| source(net, *c)).collect();
        for x in 0..made.len() {
            for y in x + 1..made.len() {
                if sources[x] == sources[y] {
                    continue;
                }
                let close = dense[x].iter().any(|p| dense[y].iter().any(|q| p.distance(*q) < 2.6));
                if close {
                    let (cx, cy) = (made[x], made[y]);
                    net.lanes[cx as usize].conflicts.push(cy);
                    net.lanes[cy as usize].conflicts.push(cx);
                    if has_priority(net, n, cy, cx) {
                        net.lanes[cx as usize].yields_to.push(cy);
                    } else if has_priority(net, n, cx, cy) {
                        net.lanes[cy as usize].yields_to.push(cx);
                    }
                }
            }
        }
        // Crosswalks crossed by each connector.
        for (x, c) in made.iter().enumerate() {
            let mut crossings = Vec::new();
            for cw in net.crosswalk_of[n].iter().flatten() {
                let poly = &net.crosswalks[*cw].polygon;
                let inside: Vec<usize> = (0..dense[x].len()).filter(|&i| point_in_polygon(dense[x][i], poly)).collect();
                if let (Some(first), Some(last)) = (inside.first(), inside.last()) {
                    crossings.push((*cw, (*first as f64 - 1.5).max(0.0), *last as f64 + 1.5));
                }
            }
            net.lanes[*c as usize].crossings = crossings;
        }
    }
}

/// Whether connector `a` has priority over connector `b` at junction `n`.
fn has_priority(net: &Network, n: usize, a: u32, b: u32) -> bool {
    let (Role::Connector { from_arm: fa, movement: ma, .. }, Role::Connector { from_arm: fb, movement: mb, .. }) =
        (&net.lanes[a as usize].role, &net.lanes[b as usize].role)
    else {
        return false;
    };
    match &net.nodes[n].control {
        // Under the same green, turning left yields to the oncoming traffic.
        Control::Signal(plan) => {
            let same_phase = plan.phases.iter().any(|p| p.contains(fa) && p.contains(fb));
            same_phase && *mb == Movement::Left && *ma != Movement::Left
        }
        Control::TwoWayStop { major } => major.contains(fa) && !major.contains(fb),
        _ => false,
    }
}

/// Sidewalks along both sides of every road and the corner and crossing legs between them.
fn build_sidewalks(net: &mut Network) {
    let lane_w = net.lane_w;
    // End point of the sidewalk on `side` (0 = left of a→b, 1 = right) at `end` (0 = a, 1 = b).
    let mut end_points: Vec<Point> = Vec::new();
    let mut end_id = vec![[[usize::MAX; 2]; 2]; net.roads.len()];
    for r in 0..net.roads.len() {
        let road = net.roads[r].clone();
        let len = road.centre.length();
        let cw_centre =
            |node: &Node| if node.setback > 0.0 { node.setback - 1.0 - 0.5 * CROSSWALK_WIDTH_M } else { 0.0 };
        let (sa, sb) = (cw_centre(&net.nodes[road.a]), len - cw_centre(&net.nodes[road.b]));
        for side in 0..2 {
            let off = road.kerb(side == 1, lane_w) + SIDEWALK_OFFSET_M;
            let sign = if side == 0 { 1.0 } else { -1.0 };
            let pts: Vec<Point> =
                resample(&road.centre, sa, sb, 4.0).into_iter().map(|(_, p, l)| p + l * (sign * off)).collect();
            for end in 0..2 {
                end_id[r][side][end] = end_points.len();
                end_points.push(if end == 0 { pts[0] } else { *pts.last().unwrap() });
            }
            net.legs.push(PedLeg {
                ends: [end_id[r][side][0], end_id[r][side][1]],
                path: Path::new(pts),
                crossing: None,
            });
        }
    }
    for n in 0..net.nodes.len() {
        if matches!(net.nodes[n].control, Control::Terminal) {
            continue;
        }
        let arms = net.nodes[n].arms.clone();
        // The sidewalk end on the counter-clockwise (left, looking out) side of each arm.
        let ccw_end = |arm: &Arm| {
            let end = if arm.at_start { 0 } else { 1 };
            let side = if arm.at_start { 0 } else { 1 };
            end_id[arm.road][side][end]
        };
        let cw_end = |arm: &Arm| {
            let end = if arm.at_start { 0 } else { 1 };
            let side = if arm.at_start { 1 } else { 0 };
            end_id[arm.road][side][end]
        };
        for (ai, arm) in arms.iter().enumerate() {
            let next = &arms[(ai + 1) % arms.len()];
            let (p, q) = (ccw_end(arm), cw_end(next));
            net.legs.push(PedLeg { ends: [p, q], path: Path::new(vec![end_points[p], end_points[q]]), crossing: None });
            let (p, q) = (cw_end(arm), ccw_end(arm));
            if let Some(cw) = net.crosswalk_of[n][ai] {
                net.legs.push(PedLeg {
                    ends: [p, q],
                    path: Path::new(vec![end_points[p], end_points[q]]),
                    crossing: Some((cw, n, ai)),
                });
            }
        }
    }
    net.legs_at = vec![vec![]; end_points.len()];
    for (i, leg) in net.legs.iter().enumerate() {
        net.legs_at[leg.ends[0]].push(i);
        net.legs_at[leg.ends[1]].push(i);
    }
}

fn build_parking(net: &mut Network, rng: &mut Rng) {
    let lane_w = net.lane_w;
    for road in &net.roads {
        let len = road.centre.length();
        for side in 0..2 {
            if !road.parking[side] {
                continue;
            }
            let occupancy = rng.uniform(0.45, 0.85);
            let off = road.lanes_per_dir as f64 * lane_w + 1.2;
            let mut s = 28.0;
            while s < len - 28.0 {
                if rng.chance(occupancy) {
                    let pose = road.centre.pose_at(s, 0);
                    let left = Point::from_heading(pose.heading).perp_left();
                    let (pos, yaw) = if side == 0 {
                        (pose.position + left * off, wrap_angle(pose.heading + std::f64::consts::PI))
                    } else {
                        (pose.position - left * off, pose.heading)
                    };
                    net.parking.push(ParkingSpot { pos, yaw });
                }
                s += 6.6;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signal_plan_cycles_green_yellow_red_and_predicts_green() {
        let plan = SignalPlan {
            phases: vec![vec![0, 2], vec![1]],
            green_s: vec![20.0, 10.0],
            yellow_s: 4.0,
            all_red_s: 2.0,
            offset_s: 0.0,
        };
        assert_eq!(plan.light(0, 5.0), LightState::Green);
        assert_eq!(plan.light(2, 21.0), LightState::Yellow);
        assert_eq!(plan.light(0, 25.0), LightState::Red);
        assert_eq!(plan.light(1, 25.0), LightState::Red, "all-red clearance");
        assert_eq!(plan.light(1, 27.0), LightState::Green);
        assert!((plan.time_to_green(1, 5.0) - 21.0).abs() < 1e-9);
        assert!((plan.time_to_green(0, 27.0) - 15.0).abs() < 1e-9);
        assert_eq!(plan.time_to_green(0, 3.0), 0.0);
        // Never green at once for conflicting phases.
        for k in 0..420 {
            let t = k as f64 * 0.1;
            assert!(!(plan.light(0, t) == LightState::Green && plan.light(1, t) == LightState::Green));
        }
    }
}
