//! The microscopic traffic model that drives the generated world at generation time.
//!
//! Vehicles follow lanes with the Intelligent Driver Model (Treiber et al.), change lanes when
//! their route needs it or a faster lane is safe, turn at junctions, stop for red and for
//! yellow when they comfortably can, halt at stop signs, and enter a junction only holding a
//! reservation on their connector that no conflicting connector holds (gap acceptance
//! against traffic with priority). Pedestrians walk the sidewalks and cross at crosswalks when
//! their light and the traffic allow; vehicles yield to them. Drivers differ in desired speed,
//! headway, acceleration and braking.

use crate::geometry::{wrap_angle, Point};
use crate::map::TrafficControl;
use crate::model::{AgentKind, Extent, LightState};
use crate::rng::Rng;

use super::network::{Control, Movement, Network, Role};

/// Simulation step, s (the recording rate).
pub(crate) const DT: f64 = 0.1;
/// Strongest braking any driver applies, m/s².
const B_MAX: f64 = 8.0;
/// Deceleration a driver accepts to stop for a yellow light, m/s².
const B_YELLOW: f64 = 3.0;
/// How far ahead vehicles look for a leader, m.
const LOOKAHEAD_M: f64 = 150.0;
/// How long a pedestrian lets waiting drivers go first at a crossing without lights, s.
const PED_PATIENCE_S: f64 = 12.0;

/// A driver's character.
#[derive(Clone, Debug)]
pub(crate) struct Driver {
    pub speed_factor: f64,
    pub fixed_speed: Option<f64>,
    pub headway_s: f64,
    pub a_max: f64,
    pub b_comf: f64,
    pub s0: f64,
    pub gap_accept_s: f64,
}

#[derive(Clone, Debug)]
struct LaneChange {
    from: u32,
    s_start: f64,
    dist: f64,
    offset0: f64,
}

/// A vehicle of the traffic model.
#[derive(Clone, Debug)]
pub(crate) struct Vehicle {
    pub id: u64,
    pub kind: AgentKind,
    pub extent: Extent,
    pub driver: Driver,
    pub lane: u32,
    pub s: f64,
    pub v: f64,
    pub a: f64,
    movement: Option<Movement>,
    next: Option<u32>,
    reserved: Option<u32>,
    stopped_at_sign: bool,
    lc: Option<LaneChange>,
    pub alive: bool,
    /// Segment of the lane path near `s` (a hint for pose look-ups).
    seg: usize,
    /// Pose computed at the end of the last step.
    pub pos: Point,
    pub yaw: f64,
    /// Events seen while recording (for choosing interesting egos).
    pub red_stop: bool,
    pub turned: bool,
    pub lane_changes: u32,
}

/// A pedestrian.
#[derive(Clone, Debug)]
pub(crate) struct Pedestrian {
    pub id: u64,
    pub extent: Extent,
    speed: f64,
    leg: usize,
    forward: bool,
    s: f64,
    /// Leg waited for (a crossing), with the time waited.
    waiting: Option<(usize, f64)>,
    seg: usize,
    pub pos: Point,
    pub yaw: f64,
    pub moving: bool,
}

/// The whole traffic state.
pub(crate) struct Traffic<'n> {
    pub net: &'n Network,
    pub t: f64,
    pub vehicles: Vec<Vehicle>,
    pub peds: Vec<Pedestrian>,
    rng: Rng,
    next_id: u64,
    entry_rate: Vec<f64>,
    occ: Vec<Vec<(f64, u32)>>,
    reservations: Vec<u16>,
    source_of: Vec<u32>,
    crosswalk_busy: Vec<bool>,
    crossers_of: Vec<Vec<(u32, f64, f64)>>,
    /// Per step: `crossing_traffic` of each crosswalk, once asked.
    crossing_cache: Vec<Option<(bool, bool)>>,
}

impl Driver {
    fn sample(kind: AgentKind, rng: &mut Rng) -> Driver {
        let heavy = matches!(kind, AgentKind::Bus | AgentKind::Truck);
        Driver {
            speed_factor: rng.normal_clamped(1.0, 0.1, 0.8, 1.25) * if heavy { 0.9 } else { 1.0 },
            fixed_speed: match kind {
                AgentKind::Cyclist => Some(rng.uniform(4.0, 7.0)),
                _ => None,
            },
            headway_s: if heavy { rng.uniform(1.5, 2.2) } else { rng.uniform(0.9, 1.8) },
            a_max: match kind {
                AgentKind::Bus | AgentKind::Truck => rng.uniform(0.7, 1.1),
                AgentKind::Cyclist => rng.uniform(0.8, 1.2),
                AgentKind::Other => rng.uniform(1.8, 2.6),
                _ => rng.uniform(1.2, 2.2),
            },
            b_comf: rng.uniform(1.6, 2.6),
            s0: rng.uniform(1.5, 2.5),
            gap_accept_s: rng.uniform(5.5, 8.0),
        }
    }
}

fn sample_vehicle_kind(rng: &mut Rng) -> (AgentKind, Extent) {
    let kind = [AgentKind::Car, AgentKind::Truck, AgentKind::Bus, AgentKind::Cyclist, AgentKind::Other]
        [rng.weighted(&[0.8, 0.06, 0.04, 0.07, 0.03])];
    let extent = match kind {
        AgentKind::Car => Extent {
            length_m: rng.normal_clamped(4.6, 0.35, 3.8, 5.4),
            width_m: rng.normal_clamped(1.85, 0.1, 1.6, 2.1),
        },
        AgentKind::Truck => Extent { length_m: rng.uniform(6.5, 9.5), width_m: rng.uniform(2.35, 2.55) },
        AgentKind::Bus => Extent { length_m: rng.uniform(11.5, 12.5), width_m: 2.55 },
        AgentKind::Cyclist => Extent { length_m: 1.8, width_m: 0.7 },
        _ => Extent { length_m: 2.1, width_m: 0.8 },
    };
    (kind, extent)
}

fn smooth(p: f64) -> f64 {
    let p = p.clamp(0.0, 1.0);
    p * p * (3.0 - 2.0 * p)
}

impl Pedestrian {
    /// Walking speed when moving, m/s.
    pub fn speed_mps(&self) -> f64 {
        self.speed
    }
}

impl<'n> Traffic<'n> {
    /// A populated network: vehicles spread over the road lanes, pedestrians on the sidewalks.
    pub fn new(net: &'n Network, rng: &mut Rng) -> Self {
        let mut source_of = vec![u32::MAX; net.lanes.len()];
        for (i, l) in net.lanes.iter().enumerate() {
            for c in &l.connectors {
                source_of[*c as usize] = i as u32;
            }
        }
        let mut crossers_of = vec![vec![]; net.crosswalks.len()];
        for (i, l) in net.lanes.iter().enumerate() {
            for &(cw, a, b) in &l.crossings {
                crossers_of[cw].push((i as u32, a, b));
            }
        }
        let demand = rng.uniform(0.07, 0.18);
        let entry_rate = net.entry_lanes.iter().map(|_| demand * rng.uniform(0.6, 1.4)).collect();
        let mut tr = Traffic {
            net,
            t: 0.0,
            vehicles: vec![],
            peds: vec![],
            rng: Rng::new(rng.next_u64()),
            next_id: 1,
            entry_rate,
            occ: vec![vec![]; net.lanes.len()],
            reservations: vec![0; net.lanes.len()],
            source_of,
            crosswalk_busy: vec![false; net.crosswalks.len()],
            crossing_cache: vec![None; net.crosswalks.len()],
            crossers_of,
        };
        let spacing = rng.uniform(20.0, 40.0);
        for lane in 0..net.lanes.len() as u32 {
            if !matches!(net.lanes[lane as usize].role, Role::Road) {
                continue;
            }
            let len = net.lanes[lane as usize].path.length();
            let mut s = rng.uniform(6.0, spacing);
            while s < len - 25.0 {
                tr.spawn(lane, s, None);
                s += spacing * rng.uniform(0.6, 1.5);
            }
        }
        let walk_len: f64 = net.legs.iter().filter(|l| l.crossing.is_none()).map(|l| l.path.length()).sum();
        let n_peds = (walk_len / rng.uniform(5.0, 10.0)) as usize;
        let sidewalks: Vec<usize> = (0..net.legs.len())
            .filter(|&i| net.legs[i].crossing.is_none() && net.legs[i].path.length() > 10.0)
            .collect();
        for _ in 0..n_peds {
            let leg = sidewalks[tr.rng.below(sidewalks.len())];
            let s = tr.rng.uniform(0.0, net.legs[leg].path.length());
            let size = tr.rng.uniform(0.5, 0.8);
            let id = tr.next_id;
            tr.next_id += 1;
            let forward = tr.rng.chance(0.5);
            tr.peds.push(Pedestrian {
                id,
                extent: Extent { length_m: size, width_m: size },
                speed: tr.rng.normal_clamped(1.3, 0.2, 0.8, 1.8),
                leg,
                forward,
                s,
                waiting: None,
                seg: 0,
                pos: Point::default(),
                yaw: 0.0,
                moving: true,
            });
        }
        tr.update_poses();
        tr
    }

    /// Allocates a new track id (for parked cars, which the recorder adds).
    pub fn new_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    fn spawn(&mut self, lane: u32, s: f64, speed: Option<f64>) {
        let (kind, extent) = sample_vehicle_kind(&mut self.rng);
        let driver = Driver::sample(kind, &mut self.rng);
        let id = self.new_id();
        let mut v = Vehicle {
            id,
            kind,
            extent,
            driver,
            lane,
            s,
            v: 0.0,
            a: 0.0,
            movement: None,
            next: None,
            reserved: None,
            stopped_at_sign: false,
            lc: None,
            alive: true,
            seg: 0,
            pos: Point::default(),
            yaw: 0.0,
            red_stop: false,
            turned: false,
            lane_changes: 0,
        };
        v.v = speed.unwrap_or(0.8 * self.desired_speed(&v, lane));
        self.plan_movement(&mut v);
        self.vehicles.push(v);
    }

    fn desired_speed(&self, v: &Vehicle, lane: u32) -> f64 {
        let limit = self.net.lanes[lane as usize].speed_limit;
        match v.driver.fixed_speed {
            Some(f) => f.min(limit),
            None => limit * v.driver.speed_factor,
        }
    }

    /// Chooses the turn at the end of the vehicle's road lane and the connector for it.
    fn plan_movement(&mut self, v: &mut Vehicle) {
        let lane = &self.net.lanes[v.lane as usize];
        v.movement = None;
        v.next = None;
        if lane.exits_map || lane.end_node.is_none() {
            return;
        }
        // Movements offered by the lanes of this road direction.
        let group = self.group_of(v.lane);
        let mut offered: Vec<Movement> = Vec::new();
        for l in &group {
            for c in &self.net.lanes[*l as usize].connectors {
                if let Role::Connector { movement, .. } = self.net.lanes[*c as usize].role {
                    if !offered.contains(&movement) {
                        offered.push(movement);
                    }
                }
            }
        }
        if offered.is_empty() {
            return;
        }
        let weights: Vec<f64> = offered
            .iter()
            .map(|m| match m {
                Movement::Straight => 0.5,
                Movement::Left => 0.25,
                Movement::Right => 0.25,
            })
            .collect();
        v.movement = Some(offered[self.rng.weighted(&weights)]);
        v.next = self.connector_for(v.lane, v.movement, v.id);
    }

    fn connector_for(&self, lane: u32, movement: Option<Movement>, id: u64) -> Option<u32> {
        let cands: Vec<u32> = self.net.lanes[lane as usize]
            .connectors
            .iter()
            .copied()
            .filter(|c| matches!(self.net.lanes[*c as usize].role, Role::Connector { movement: m, .. } if Some(m) == movement))
            .collect();
        if cands.is_empty() {
            None
        } else {
            Some(cands[(id as usize) % cands.len()])
        }
    }

    /// The parallel lanes of a road direction, innermost first.
    fn group_of(&self, lane: u32) -> Vec<u32> {
        let mut first = lane;
        while let Some(l) = self.net.lanes[first as usize].left {
            first = l;
        }
        let mut out = vec![first];
        while let Some(r) = self.net.lanes[*out.last().unwrap() as usize].right {
            out.push(r);
        }
        out
    }

    fn lane_len(&self, lane: u32) -> f64 {
        self.net.lanes[lane as usize].path.length()
    }

    /// Lanes after the current one along the vehicle's route.
    fn ahead(&self, v: &Vehicle) -> [Option<u32>; 2] {
        match self.net.lanes[v.lane as usize].role {
            Role::Road => [v.next, v.next.map(|c| self.net.connector_exit(c))],
            Role::Connector { .. } => {
                let exit = self.net.connector_exit(v.lane);
                [Some(exit), None]
            }
        }
    }

    fn rebuild_occupancy(&mut self) {
        for o in &mut self.occ {
            o.clear();
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            if !v.alive {
                continue;
            }
            self.occ[v.lane as usize].push((v.s, i as u32));
            if let Some(lc) = &v.lc {
                let s_from = v.s * self.lane_len(lc.from) / self.lane_len(v.lane);
                self.occ[lc.from as usize].push((s_from, i as u32));
            }
        }
        for o in &mut self.occ {
            o.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
    }

    /// Nearest vehicle ahead of position `s` on `lane` and then along `next`: (gap, speed).
    fn leader_from(&self, me: u32, lane: u32, s: f64, next: [Option<u32>; 2]) -> Option<(f64, f64)> {
        let my_half = 0.5 * self.vehicles[me as usize].extent.length_m;
        let mut base = -s;
        let lanes = std::iter::once(Some(lane)).chain(next).flatten();
        for (k, l) in lanes.enumerate() {
            for &(so, j) in &self.occ[l as usize] {
                if j == me || (k == 0 && so <= s) {
                    continue;
                }
                let o = &self.vehicles[j as usize];
                let gap = base + so - my_half - 0.5 * o.extent.length_m;
                return Some((gap, o.v));
            }
            base += self.lane_len(l);
            if base > LOOKAHEAD_M {
                break;
            }
        }
        None
    }

    /// Nearest vehicle behind `s` on `lane`: (gap, speed, driver's comfortable braking).
    fn follower_on(&self, me: u32, lane: u32, s: f64) -> Option<(f64, f64, u32)> {
        let my_half = 0.5 * self.vehicles[me as usize].extent.length_m;
        self.occ[lane as usize].iter().rev().find(|(so, j)| *j != me && *so < s).map(|&(so, j)| {
            let o = &self.vehicles[j as usize];
            (s - so - my_half - 0.5 * o.extent.length_m, o.v, j)
        })
    }

    fn idm(d: &Driver, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
        let free = 1.0 - (v / v0.max(0.1)).powi(4);
        let inter = match leader {
            Some((gap, vl)) => {
                let s_star = d.s0 + (v * d.headway_s + v * (v - vl) / (2.0 * (d.a_max * d.b_comf).sqrt())).max(0.0);
                (s_star / gap.max(0.1)).powi(2)
            }
            None => 0.0,
        };
        d.a_max * (free - inter)
    }

    /// Whether connector `c` can be reserved by vehicle `me` now.
    fn can_reserve(&self, me: u32, c: u32) -> bool {
        let lane = &self.net.lanes[c as usize];
        if lane.conflicts.iter().any(|q| self.reservations[*q as usize] > 0) {
            return false;
        }
        if lane.crossings.iter().any(|(cw, _, _)| self.crosswalk_busy[*cw]) {
            return false;
        }
        let me_v = &self.vehicles[me as usize];
        // Gap acceptance against approaching traffic with priority.
        for &q in &lane.yields_to {
            let src = self.source_of[q as usize];
            let light = self.net.light(src, self.t);
            if matches!(light, Some(LightState::Red)) {
                continue;
            }
            let len = self.lane_len(src);
            for &(so, j) in &self.occ[src as usize] {
                let o = &self.vehicles[j as usize];
                if o.next != Some(q) || j == me {
                    continue;
                }
                let d = len - so - 0.5 * o.extent.length_m;
                if d / o.v.max(1.0) < me_v.driver.gap_accept_s {
                    return false;
                }
            }
        }
        // Do not block the junction: room on the exit lane.
        let exit = self.net.connector_exit(c);
        if let Some(&(so, j)) = self.occ[exit as usize].first() {
            let o = &self.vehicles[j as usize];
            if so - 0.5 * o.extent.length_m < me_v.extent.length_m + 3.0 && o.v < 3.0 {
                return false;
            }
        }
        true
    }

    /// Acceleration of vehicle `i`, with its junction and lane-change decisions.
    fn decide(&mut self, i: usize) -> f64 {
        let me = i as u32;
        let v = self.vehicles[i].clone();
        let lane = &self.net.lanes[v.lane as usize];
        let ahead = self.ahead(&v);
        let half = 0.5 * v.extent.length_m;
        let mut v0 = self.desired_speed(&v, v.lane);
        // Slow down ahead of slower lanes (turns).
        let mut dist = self.lane_len(v.lane) - v.s;
        for l in ahead.iter().flatten() {
            let vl = self.desired_speed(&v, *l);
            v0 = v0.min((vl * vl + 2.0 * v.driver.b_comf * dist.max(0.0)).sqrt());
            dist += self.lane_len(*l);
        }
        let mut leader = self.leader_from(me, v.lane, v.s, ahead);
        if let Some(lc) = &v.lc {
            let s_from = v.s * self.lane_len(lc.from) / self.lane_len(v.lane);
            if let Some(l2) = self.leader_from(me, lc.from, s_from, [None, None]) {
                if leader.is_none_or(|l| l2.0 < l.0) {
                    leader = Some(l2);
                }
            }
        }
        let mut obstacles: Vec<f64> = Vec::new();

        // Junction entry.
        if let (Role::Road, Some(c)) = (&lane.role, v.next) {
            let d_end = self.lane_len(v.lane) - v.s - half;
            let mut must_stop = false;
            match lane.control {
                TrafficControl::Signal => match self.net.light(v.lane, self.t) {
                    Some(LightState::Red) => must_stop = d_end > -0.5,
                    Some(LightState::Yellow) => must_stop = d_end > v.v * v.v / (2.0 * B_YELLOW),
                    _ => {}
                },
                TrafficControl::Stop if !v.stopped_at_sign => {
                    must_stop = d_end > -0.5;
                    if v.v < 0.3 && d_end < 3.0 {
                        self.vehicles[i].stopped_at_sign = true;
                        must_stop = false;
                    }
                }
                _ => {}
            }
            if must_stop && v.reserved == Some(c) && d_end > v.v * v.v / (2.0 * B_MAX) {
                self.vehicles[i].reserved = None;
                self.reservations[c as usize] -= 1;
            }
            let reserved = self.vehicles[i].reserved == Some(c);
            if !reserved && !must_stop {
                let reach = v.v * v.v / (2.0 * v.driver.b_comf) + 12.0;
                let cannot_stop = d_end < v.v * v.v / (2.0 * B_MAX) - 0.5;
                // Only the first vehicle of the lane asks for the junction.
                let first = self.occ[v.lane as usize].iter().all(|&(so, j)| j == me || so <= v.s);
                if d_end < reach && (cannot_stop || (first && self.can_reserve(me, c))) {
                    self.vehicles[i].reserved = Some(c);
                    self.reservations[c as usize] += 1;
                }
            }
            if self.vehicles[i].reserved != Some(c) && d_end > -1.0 {
                obstacles.push(d_end - 0.5);
            }
        }
        // Pedestrians on crosswalks along the route.
        let (conn, conn_start) = match lane.role {
            Role::Connector { .. } => (Some(v.lane), -v.s),
            Role::Road => (v.next, self.lane_len(v.lane) - v.s),
        };
        if let Some(c) = conn {
            for &(cw, s_in, _) in &self.net.lanes[c as usize].crossings {
                let d = conn_start + s_in - half;
                if self.crosswalk_busy[cw] && d > -0.5 && d < 60.0 {
                    obstacles.push(d - 1.0);
                }
            }
        }

        let mut a = Self::idm(&v.driver, v.v, v0, leader);
        for gap in obstacles {
            a = a.min(Self::idm(&v.driver, v.v, v0, Some((gap, 0.0))));
        }
        if matches!(lane.control, TrafficControl::Signal)
            && v.v < 0.5
            && matches!(self.net.light(v.lane, self.t), Some(LightState::Red))
        {
            self.vehicles[i].red_stop = true;
        }
        self.consider_lane_change(i, a, leader, v0);
        a.clamp(-B_MAX, v.driver.a_max)
    }

    fn consider_lane_change(&mut self, i: usize, a_here: f64, leader: Option<(f64, f64)>, v0: f64) {
        let v = self.vehicles[i].clone();
        let lane = &self.net.lanes[v.lane as usize];
        if v.lc.is_some() || v.reserved.is_some() || !matches!(lane.role, Role::Road) || lane.end_node.is_none() {
            return;
        }
        let len = self.lane_len(v.lane);
        let lc_dist = (v.v * 3.5).clamp(15.0, 45.0);
        let room = len - v.s - lc_dist - 20.0;
        let mandatory = v.movement.is_some() && v.next.is_none();
        if mandatory && room < 0.0 {
            // Too late: take a turn this lane offers.
            let mut vv = self.vehicles[i].clone();
            let offered: Vec<Movement> = lane
                .connectors
                .iter()
                .filter_map(|c| match self.net.lanes[*c as usize].role {
                    Role::Connector { movement, .. } => Some(movement),
                    _ => None,
                })
                .collect();
            if let Some(m) = offered.first() {
                vv.movement = Some(*m);
                vv.next = self.connector_for(vv.lane, vv.movement, vv.id);
            }
            self.vehicles[i] = vv;
            return;
        }
        if room < 0.0 || v.s < 8.0 {
            return;
        }
        let slow_leader = leader.is_some_and(|(gap, vl)| gap < 50.0 && vl < v0 - 2.0);
        if !(mandatory || slow_leader && self.rng.chance(0.15)) {
            return;
        }
        for target in [lane.left, lane.right].into_iter().flatten() {
            let next = self.connector_for(target, v.movement, v.id);
            if v.movement.is_some() && next.is_none() {
                continue;
            }
            let (st, lateral) = self.net.lanes[target as usize].path.project(v.pos);
            let ahead_t = [next, next.map(|c| self.net.connector_exit(c))];
            let lead_t = self.leader_from(i as u32, target, st, ahead_t);
            let need_front = v.driver.s0 + 0.6 * v.v;
            if lead_t.is_some_and(|(gap, _)| gap < need_front) {
                continue;
            }
            if let Some((gap, vf, j)) = self.follower_on(i as u32, target, st) {
                let f = &self.vehicles[j as usize];
                let need_back = f.driver.s0 + 0.9 * vf + (vf - v.v).max(0.0) * 1.5;
                let a_f = Self::idm(&f.driver, vf, self.desired_speed(f, target), Some((gap, v.v)));
                if gap < need_back || a_f < -2.0 {
                    continue;
                }
            }
            if !mandatory {
                let a_t = Self::idm(&v.driver, v.v, v0, lead_t);
                if a_t - a_here < 0.5 {
                    continue;
                }
            }
            let left = lane.left == Some(target);
            let veh = &mut self.vehicles[i];
            veh.lc = Some(LaneChange {
                from: veh.lane,
                s_start: st,
                dist: lc_dist,
                offset0: if left { -lateral } else { lateral },
            });
            veh.lane = target;
            veh.seg = 0;
            veh.s = st;
            veh.next = next;
            veh.lane_changes += 1;
            // Others see the vehicle in its new lane at once.
            self.occ[target as usize].push((st, i as u32));
            self.occ[target as usize].sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            return;
        }
    }

    /// Advances the world by one step.
    pub fn step(&mut self) {
        self.rebuild_occupancy();
        self.update_crosswalks();
        let n = self.vehicles.len();
        let mut acc = vec![0.0; n];
        for (i, a) in acc.iter_mut().enumerate() {
            if self.vehicles[i].alive {
                *a = self.decide(i);
            }
        }
        for (i, &a) in acc.iter().enumerate() {
            if self.vehicles[i].alive {
                self.advance_vehicle(i, a);
            }
        }
        self.step_pedestrians();
        self.spawn_arrivals();
        self.vehicles.retain(|v| v.alive);
        self.t += DT;
        self.update_poses();
    }

    fn advance_vehicle(&mut self, i: usize, a: f64) {
        let mut v = self.vehicles[i].clone();
        let v_new = v.v + a * DT;
        let ds = if v_new < 0.0 { v.v * v.v / (2.0 * -a) } else { 0.5 * (v.v + v_new) * DT };
        v.a = if v_new < 0.0 { -v.v / DT } else { a };
        v.v = v_new.max(0.0);
        v.s += ds;
        if let Some(lc) = &v.lc {
            if v.s - lc.s_start >= lc.dist {
                v.lc = None;
            }
        }
        loop {
            let len = self.lane_len(v.lane);
            if v.s <= len {
                break;
            }
            v.s -= len;
            let lane = &self.net.lanes[v.lane as usize];
            if lane.exits_map {
                v.alive = false;
                break;
            }
            v.lc = None;
            match lane.role {
                Role::Road => {
                    let Some(c) = v.next.or_else(|| lane.connectors.first().copied()) else {
                        v.alive = false;
                        break;
                    };
                    if v.reserved != Some(c) {
                        // Entered without a reservation (could not stop): take it now.
                        if let Some(r) = v.reserved.take() {
                            self.reservations[r as usize] -= 1;
                        }
                        self.reservations[c as usize] += 1;
                        v.reserved = Some(c);
                    }
                    if matches!(
                        self.net.lanes[c as usize].role,
                        Role::Connector { movement: Movement::Left | Movement::Right, .. }
                    ) {
                        v.turned = true;
                    }
                    v.lane = c;
                    v.seg = 0;
                }
                Role::Connector { .. } => {
                    v.lane = self.net.connector_exit(v.lane);
                    v.seg = 0;
                    v.stopped_at_sign = false;
                    self.plan_movement(&mut v);
                }
            }
        }
        // Release the junction once the rear has left the connector.
        if let Some(r) = v.reserved {
            let past = v.lane != r && v.lane != self.source_of[r as usize];
            if !v.alive || (past && v.s > 0.5 * v.extent.length_m + 0.5) {
                self.reservations[r as usize] -= 1;
                v.reserved = None;
            }
        }
        self.vehicles[i] = v;
    }

    fn update_crosswalks(&mut self) {
        for b in &mut self.crosswalk_busy {
            *b = false;
        }
        for c in &mut self.crossing_cache {
            *c = None;
        }
        for p in &self.peds {
            if p.waiting.is_none() {
                if let Some((cw, _, _)) = self.net.legs[p.leg].crossing {
                    self.crosswalk_busy[cw] = true;
                }
            }
        }
    }

    /// Whether a pedestrian may start across crosswalk `cw` (at junction `n`, arm `arm`) now.
    fn may_cross(&mut self, cw: usize, n: usize, arm: usize, crossing_s: f64, waited_s: f64) -> bool {
        let signalised = if let Control::Signal(plan) = &self.net.nodes[n].control {
            if plan.light(arm, self.t) != LightState::Red || plan.time_to_green(arm, self.t) < crossing_s + 2.0 {
                return false;
            }
            true
        } else {
            false
        };
        let (drivers_waiting, vehicles_clear) = match self.crossing_cache[cw] {
            Some(c) => c,
            None => {
                let c = self.crossing_traffic(cw);
                self.crossing_cache[cw] = Some(c);
                c
            }
        };
        // Without a light, people let a waiting driver go first unless they have waited long
        // or others are already crossing.
        if !signalised && !self.crosswalk_busy[cw] && waited_s < PED_PATIENCE_S && drivers_waiting {
            return false;
        }
        vehicles_clear
    }

    /// For crosswalk `cw`: whether a driver waits at a stop line to drive across it, and
    /// whether every vehicle that will cross it soon could still stop before it.
    fn crossing_traffic(&self, cw: usize) -> (bool, bool) {
        let mut waiting = false;
        for &(c, s_in, s_out) in &self.crossers_of[cw] {
            for &(s, j) in &self.occ[c as usize] {
                let o = &self.vehicles[j as usize];
                if s - 0.5 * o.extent.length_m < s_out + 1.0 {
                    return (waiting, false);
                }
            }
            let src = self.source_of[c as usize];
            let len = self.lane_len(src);
            for &(s, j) in &self.occ[src as usize] {
                let o = &self.vehicles[j as usize];
                if o.next != Some(c) {
                    continue;
                }
                let d_line = len - s - 0.5 * o.extent.length_m;
                waiting |= o.v < 0.5 && d_line < 6.0;
                let committed = o.reserved == Some(c) || o.v > 0.5;
                if committed && d_line + s_in < o.v * o.v / (2.0 * 2.0) + 2.0 * o.v + 5.0 {
                    return (waiting, false);
                }
            }
        }
        (waiting, true)
    }

    fn step_pedestrians(&mut self) {
        for k in 0..self.peds.len() {
            let mut p = self.peds[k].clone();
            if let Some((leg, waited)) = p.waiting {
                let (cw, n, arm) = self.net.legs[leg].crossing.unwrap();
                let crossing_s = self.net.legs[leg].path.length() / p.speed;
                if self.may_cross(cw, n, arm, crossing_s, waited) {
                    let at = self.end_point_of(&p);
                    p.forward = self.net.legs[leg].ends[0] == at;
                    p.leg = leg;
                    p.seg = 0;
                    p.s = if p.forward { 0.0 } else { self.net.legs[leg].path.length() };
                    p.waiting = None;
                    self.crosswalk_busy[cw] = true;
                } else if waited > 45.0 {
                    p.waiting = None;
                    self.choose_next_leg(&mut p, false);
                } else {
                    p.waiting = Some((leg, waited + DT));
                }
                self.peds[k] = p;
                continue;
            }
            let len = self.net.legs[p.leg].path.length();
            p.s += if p.forward { p.speed * DT } else { -p.speed * DT };
            if p.s > len || p.s < 0.0 {
                p.s = p.s.clamp(0.0, len);
                self.choose_next_leg(&mut p, true);
            }
            self.peds[k] = p;
        }
    }

    fn end_point_of(&self, p: &Pedestrian) -> usize {
        let leg = &self.net.legs[p.leg];
        if p.forward {
            leg.ends[1]
        } else {
            leg.ends[0]
        }
    }

    fn choose_next_leg(&mut self, p: &mut Pedestrian, allow_crossing: bool) {
        let at = self.end_point_of(p);
        let options: Vec<usize> = self.net.legs_at[at].iter().copied().filter(|l| *l != p.leg).collect();
        let crossings: Vec<usize> = options.iter().copied().filter(|l| self.net.legs[*l].crossing.is_some()).collect();
        let walks: Vec<usize> = options.iter().copied().filter(|l| self.net.legs[*l].crossing.is_none()).collect();
        if allow_crossing && !crossings.is_empty() && (walks.is_empty() || self.rng.chance(0.3)) {
            p.waiting = Some((crossings[self.rng.below(crossings.len())], 0.0));
            return;
        }
        let leg = if walks.is_empty() { p.leg } else { walks[self.rng.below(walks.len())] };
        p.forward = self.net.legs[leg].ends[0] == at;
        if leg == p.leg && walks.is_empty() {
            // Dead end: turn around.
            p.forward = !p.forward;
        }
        p.leg = leg;
        p.seg = 0;
        p.s = if p.forward { 0.0 } else { self.net.legs[leg].path.length() };
    }

    fn spawn_arrivals(&mut self) {
        for k in 0..self.net.entry_lanes.len() {
            let lane = self.net.entry_lanes[k];
            if !self.rng.chance(self.entry_rate[k] * DT) {
                continue;
            }
            let first = self
                .vehicles
                .iter()
                .filter(|v| v.alive && (v.lane == lane || v.lc.as_ref().is_some_and(|l| l.from == lane)))
                .map(|v| (v.s - 0.5 * v.extent.length_m, v.v))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let clear = first.is_none_or(|(s, _)| s > 30.0);
            if clear {
                let speed = first.map(|(_, v)| v);
                self.spawn(lane, 7.0, speed.map(|s| s.min(12.0)));
                let v = self.vehicles.last_mut().unwrap();
                if let Some(sp) = speed {
                    v.v = v.v.min(sp + 2.0);
                }
            }
        }
    }

    /// Recomputes every agent's position and heading from its lane state.
    pub fn update_poses(&mut self) {
        for v in &mut self.vehicles {
            let path = &self.net.lanes[v.lane as usize].path;
            let pose = path.pose_at(v.s, v.seg);
            v.seg = pose.segment;
            let left = Point::from_heading(pose.heading).perp_left();
            let (lat, slope) = match &v.lc {
                Some(lc) => {
                    let p = ((v.s - lc.s_start) / lc.dist).clamp(0.0, 1.0);
                    (lc.offset0 * (1.0 - smooth(p)), -lc.offset0 * 6.0 * p * (1.0 - p) / lc.dist)
                }
                None => (0.0, 0.0),
            };
            v.pos = pose.position + left * lat;
            v.yaw = wrap_angle(pose.heading + slope.atan());
        }
        for p in &mut self.peds {
            let path = &self.net.legs[p.leg].path;
            let pose = path.pose_at(p.s, p.seg);
            p.seg = pose.segment;
            p.pos = pose.position;
            p.moving = p.waiting.is_none();
            if p.moving {
                p.yaw = if p.forward { pose.heading } else { wrap_angle(pose.heading + std::f64::consts::PI) };
            }
        }
    }
}
