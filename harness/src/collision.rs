//! Collisions between the ego and the agents of a frame, typed front / rear / side exactly as
//! l5kit types them (reference §2.4):
//!
//! - agents are visited in the order of the source's rows; only the first agent whose box meets
//!   the ego box (touching counts) is typed, and the others of that frame are not looked at;
//! - a range prefilter skips agents whose centres are at least the sum of the two half-diagonals
//!   apart (strict `<` keeps an agent);
//! - the type is the ego side (front, rear, left, right, in that order) with the longest stretch
//!   inside the agent box; ties go to the earlier side, so an agent wholly inside the ego box (all
//!   stretches zero) counts as front; left and right are both side.

use scenarios::columns::{half_sides, FrameColumns};
use scenarios::{AgentState, OrientedBox, Point};

use crate::kinematics::LocalFrame;
use serde::{Deserialize, Serialize};

/// Which part of the ego hit an agent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionType {
    /// The ego's front edge.
    Front,
    /// The ego's rear edge.
    Rear,
    /// The ego's left or right edge.
    Side,
}

impl CollisionType {
    /// Lower-case name, as in tables and JSON.
    pub fn name(self) -> &'static str {
        match self {
            CollisionType::Front => "front",
            CollisionType::Rear => "rear",
            CollisionType::Side => "side",
        }
    }
}

/// nuPlan's class of a collision (`no_ego_at_fault_collisions`), beside l5kit's type: who was
/// moving, and which part of the ego met the other.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionClass {
    /// The ego was stopped (at most [`STOPPED_MPS`]): never the ego's fault.
    StoppedEgo,
    /// The ego moved into an agent that was stopped: the ego's fault.
    StoppedAgent,
    /// Both moved, and the ego's front edge met the agent: the ego's fault.
    ActiveFront,
    /// Both moved, and the agent came from behind (its centre within 30° of straight back):
    /// not the ego's fault.
    ActiveRear,
    /// Both moved, any other contact: the ego's fault where it was not within one lane (changing
    /// lanes, or off its lane), as nuPlan rules.
    ActiveLateral,
}

/// At or below this speed a road user counts as stopped (nuPlan's `stopped_speed_threshold`), m/s.
pub const STOPPED_MPS: f64 = 0.05;

/// The agent is behind the ego when the angle between the ego's heading and the direction to the
/// agent's centre is more than this (nuPlan's `is_agent_behind`, 150°), rad.
pub const BEHIND_RAD: f64 = 150.0 * std::f64::consts::PI / 180.0;

impl CollisionClass {
    /// Every class, in the order of [`crate::metrics::SceneMetrics::class_frames`].
    pub const ALL: [CollisionClass; 5] = [
        CollisionClass::StoppedEgo,
        CollisionClass::StoppedAgent,
        CollisionClass::ActiveFront,
        CollisionClass::ActiveRear,
        CollisionClass::ActiveLateral,
    ];

    /// Lower-case name, as in result files.
    pub fn name(self) -> &'static str {
        match self {
            CollisionClass::StoppedEgo => "stopped_ego",
            CollisionClass::StoppedAgent => "stopped_agent",
            CollisionClass::ActiveFront => "active_front",
            CollisionClass::ActiveRear => "active_rear",
            CollisionClass::ActiveLateral => "active_lateral",
        }
    }

    /// nuPlan's class of a contact between the ego box (moving at `ego_speed_mps`) and an agent
    /// box (at `agent_speed_mps`), in its order: stopped ego, stopped agent, rear, front, lateral.
    pub fn of(ego: &OrientedBox, ego_speed_mps: f64, agent: &OrientedBox, agent_speed_mps: f64) -> Self {
        if ego_speed_mps.abs() <= STOPPED_MPS {
            CollisionClass::StoppedEgo
        } else if agent_speed_mps.abs() <= STOPPED_MPS {
            CollisionClass::StoppedAgent
        } else if is_behind(ego, agent.center) {
            CollisionClass::ActiveRear
        } else if front_edge_meets(ego, agent) {
            CollisionClass::ActiveFront
        } else {
            CollisionClass::ActiveLateral
        }
    }

    /// Whether nuPlan holds the ego at fault for this class; `within_one_lane` is whether the
    /// ego's box lay inside one lane (only a lateral contact asks).
    pub fn at_fault(self, within_one_lane: bool) -> bool {
        match self {
            CollisionClass::StoppedAgent | CollisionClass::ActiveFront => true,
            CollisionClass::ActiveLateral => !within_one_lane,
            CollisionClass::StoppedEgo | CollisionClass::ActiveRear => false,
        }
    }
}

/// Whether `point` lies behind the ego ([`BEHIND_RAD`]): the cosine of the angle between the
/// ego's heading and the direction to it below cos 150°.
pub fn is_behind(ego: &OrientedBox, point: Point) -> bool {
    Behind::of(ego).holds(point)
}

/// [`is_behind`] for many points behind one ego box: its heading and the angle's bound made once.
#[derive(Clone, Copy, Debug)]
pub struct Behind {
    center: Point,
    heading: Point,
    cos2: f64,
}

impl Behind {
    /// The test for `ego`.
    pub fn of(ego: &OrientedBox) -> Self {
        Behind { center: ego.center, heading: Point::from_heading(ego.yaw), cos2: BEHIND_RAD.cos().powi(2) }
    }

    /// Whether `point` is behind the box ([`is_behind`]).
    pub fn holds(&self, point: Point) -> bool {
        let to = point - self.center;
        let len2 = to.norm2();
        if len2 == 0.0 {
            return false;
        }
        let along = to.dot(self.heading);
        // cos(angle) < cos(150°) < 0, squared without a square root.
        along < 0.0 && along * along > self.cos2 * len2
    }
}

/// Whether the ego's front edge meets the agent's box (touching counts).
pub fn front_edge_meets(ego: &OrientedBox, agent: &OrientedBox) -> bool {
    let frame = BoxFrame::of(agent);
    let [fl, _, _, fr] = ego.corners().map(|c| frame.frame.point(c));
    frame.clipped_length(fl, fr).is_some()
}

/// A box's own frame ([`LocalFrame`] at its centre and heading) and its half-sides.
struct BoxFrame {
    frame: LocalFrame,
    /// Half-length and half-width, with a nanometre of slack so that boxes that touch exactly
    /// are not lost to rounding.
    hx: f64,
    hy: f64,
}

impl BoxFrame {
    fn of(bx: &OrientedBox) -> Self {
        BoxFrame { frame: LocalFrame::new(bx.center, bx.yaw), hx: 0.5 * bx.length + 1e-9, hy: 0.5 * bx.width + 1e-9 }
    }

    /// Length of the part of segment `a`–`b` (local points) inside the box (boundary included),
    /// or `None` when the segment misses the box.
    fn clipped_length(&self, p: Point, q: Point) -> Option<f64> {
        let d = q - p;
        let (hx, hy) = (self.hx, self.hy);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        // Liang–Barsky against |x| ≤ hx, |y| ≤ hy.
        for (den, num) in [(-d.x, p.x + hx), (d.x, hx - p.x), (-d.y, p.y + hy), (d.y, hy - p.y)] {
            if den == 0.0 {
                if num < 0.0 {
                    return None;
                }
            } else {
                let t = num / den;
                if den < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
        (t0 <= t1 + 1e-12).then(|| (t1 - t0).max(0.0) * d.norm())
    }
}

/// The type of the contact between the ego box and one agent box, if they meet.
pub fn classify(ego: &OrientedBox, agent: &OrientedBox) -> Option<CollisionType> {
    let frame = BoxFrame::of(agent);
    let [fl, rl, rr, fr] = ego.corners().map(|c| frame.frame.point(c));
    // Sides in l5kit's order: front, rear, left, right.
    let sides = [(fl, fr), (rr, rl), (fl, rl), (fr, rr)];
    let lengths: [Option<f64>; 4] = sides.map(|(a, b)| frame.clipped_length(a, b));
    let touches = lengths.iter().any(Option::is_some);
    if !touches && !ego.overlaps(agent) {
        return None;
    }
    let mut best = 0;
    for k in 1..4 {
        if lengths[k].unwrap_or(0.0) > lengths[best].unwrap_or(0.0) {
            best = k;
        }
    }
    Some(match best {
        0 => CollisionType::Front,
        1 => CollisionType::Rear,
        _ => CollisionType::Side,
    })
}

/// The first agent, in row order, that the ego box meets, with the type of the contact.
pub fn first_collision(ego: &OrientedBox, agents: &[AgentState]) -> Option<(CollisionType, u64)> {
    let ego_half_diag = ego.bounding_radius();
    agents.iter().find_map(|a| {
        let (dx, dy) = ((a.centroid.x - ego.center.x).abs(), (a.centroid.y - ego.center.y).abs());
        if out_of_reach(dx, dy, ego_half_diag, half_sides(a)) {
            return None;
        }
        contact(ego, ego_half_diag, a)
    })
}

/// [`first_collision`] over a frame whose agents are also given in columns (`columns` holds
/// `agents`' rows, [`scenarios::Scene::frame_columns`]): the range test reads the columns (28
/// bytes a row instead of 72), and only the rows it keeps are read whole. The same answer, bit
/// for bit.
pub fn first_collision_in(
    ego: &OrientedBox,
    agents: &[AgentState],
    columns: FrameColumns<'_>,
) -> Option<(CollisionType, u64)> {
    assert_eq!(agents.len(), columns.len(), "the columns hold the frame's rows");
    let ego_half_diag = ego.bounding_radius();
    let (ex, ey) = (ego.center.x, ego.center.y);
    (0..columns.len()).find_map(|r| {
        let (dx, dy) = ((columns.x[r] - ex).abs(), (columns.y[r] - ey).abs());
        if out_of_reach(dx, dy, ego_half_diag, columns.half_sides[r]) {
            return None;
        }
        contact(ego, ego_half_diag, &agents[r])
    })
}

/// The cheap rejection, with no square root: a box's half-diagonal is at most half the sum of
/// its sides, and the distance between centres is at least the larger coordinate gap, so an
/// agent this far away in x or y also fails the half-diagonal test of [`contact`] (the slack
/// keeps rounding out of it).
fn out_of_reach(dx: f64, dy: f64, ego_half_diag: f64, agent_half_sides: f64) -> bool {
    let reach = (ego_half_diag + agent_half_sides) * (1.0 + 1e-9);
    dx >= reach || dy >= reach
}

/// l5kit's range test on the half-diagonals (strict `<` keeps an agent), then the typing.
fn contact(ego: &OrientedBox, ego_half_diag: f64, a: &AgentState) -> Option<(CollisionType, u64)> {
    let b = a.footprint();
    if ego.center.distance(b.center) >= ego_half_diag + b.bounding_radius() {
        return None;
    }
    classify(ego, &b).map(|t| (t, a.track_id))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ego() -> OrientedBox {
        OrientedBox { center: Point::new(100.0, 50.0), yaw: 0.0, length: 4.87, width: 1.85 }
    }
    fn car(x: f64, y: f64, yaw: f64) -> OrientedBox {
        OrientedBox { center: Point::new(x, y), yaw, length: 4.5, width: 1.8 }
    }

    #[test]
    fn head_on_rear_end_and_side_contacts() {
        let e = ego();
        // Head-on: an oncoming car overlapping the front by 0.3 m.
        assert_eq!(
            classify(&e, &car(100.0 + 2.435 + 2.25 - 0.3, 50.0, std::f64::consts::PI)),
            Some(CollisionType::Front)
        );
        // Rear-ended: a follower 0.2 m into the rear.
        assert_eq!(classify(&e, &car(100.0 - 2.435 - 2.25 + 0.2, 50.0, 0.0)), Some(CollisionType::Rear));
        // Side swipe: a car alongside, 0.1 m into the left edge.
        assert_eq!(classify(&e, &car(100.5, 50.0 + 0.925 + 0.9 - 0.1, 0.0)), Some(CollisionType::Side));
        // T-bone from the right, a crossing car's nose 0.4 m into the right edge.
        assert_eq!(
            classify(&e, &car(100.0, 50.0 - 0.925 - 2.25 + 0.4, std::f64::consts::FRAC_PI_2)),
            Some(CollisionType::Side)
        );
    }

    #[test]
    fn touching_counts_and_just_apart_does_not() {
        let e = ego();
        let gap = 2.435 + 2.25;
        assert_eq!(classify(&e, &car(100.0 + gap, 50.0, 0.0)), Some(CollisionType::Front), "edges touching");
        assert_eq!(classify(&e, &car(100.0 + gap + 0.01, 50.0, 0.0)), None);
        assert_eq!(classify(&e, &car(100.0, 50.0 + 0.925 + 0.9 + 0.01, 0.0)), None);
    }

    #[test]
    fn a_box_inside_the_ego_counts_as_front() {
        let e = ego();
        let small = OrientedBox { center: Point::new(100.3, 50.1), yaw: 0.4, length: 0.6, width: 0.6 };
        assert_eq!(classify(&e, &small), Some(CollisionType::Front));
    }

    /// The prefiltered search, on the rows or on their columns, finds exactly what testing every
    /// row with the half-diagonal range test and `classify` finds, on random crowds packed
    /// around the ego, boundaries and damaged rows included.
    #[test]
    fn the_cheap_range_test_changes_no_answer() {
        let mut rng = scenarios::rng::Rng::new(5);
        let plain = |e: &OrientedBox, agents: &[AgentState]| {
            agents.iter().find_map(|a| {
                let b = a.footprint();
                if e.center.distance(b.center) >= e.bounding_radius() + b.bounding_radius() {
                    return None;
                }
                classify(e, &b).map(|t| (t, a.track_id))
            })
        };
        let mut hits = 0;
        for _ in 0..2000 {
            let e = OrientedBox { yaw: rng.uniform(-3.2, 3.2), ..ego() };
            let agents: Vec<AgentState> = (0..rng.below(12) as u64)
                .map(|id| {
                    let (length, width) = (rng.uniform(0.5, 12.0), rng.uniform(0.5, 3.0));
                    // Half of them exactly at the sum of the half-diagonals along one axis.
                    let reach = e.bounding_radius() + 0.5 * length.hypot(width);
                    let centroid = if rng.below(50) == 0 {
                        // A damaged row.
                        Point::new(f64::NAN, e.center.y)
                    } else if rng.below(2) == 0 {
                        Point::new(e.center.x + reach, e.center.y)
                    } else {
                        Point::new(e.center.x + rng.uniform(-9.0, 9.0), e.center.y + rng.uniform(-9.0, 9.0))
                    };
                    AgentState {
                        track_id: id,
                        kind: scenarios::AgentKind::Car,
                        centroid,
                        yaw_rad: rng.uniform(-3.2, 3.2),
                        extent: scenarios::Extent { length_m: length, width_m: width },
                        velocity_mps: Point::default(),
                    }
                })
                .collect();
            let got = first_collision(&e, &agents);
            assert_eq!(got, plain(&e, &agents));
            let columns = scenarios::columns::AgentColumns::new([agents.as_slice()]);
            assert_eq!(first_collision_in(&e, &agents, columns.frame(0)), got, "the columns' search agrees");
            hits += got.is_some() as usize;
        }
        assert!(hits > 200, "the crowds collide often enough to test the typing ({hits})");
    }

    #[test]
    fn nuplan_classes_and_fault_of_hand_built_contacts() {
        use CollisionClass::*;
        let e = ego();
        let behind = car(100.0 - 2.435 - 2.25 + 0.2, 50.0, 0.0);
        let ahead = car(100.0 + 2.435 + 2.25 - 0.2, 50.0, 0.0);
        // Beside the ego's left edge, its front short of the ego's front edge.
        let alongside = car(99.0, 50.0 + 0.925 + 0.9 - 0.1, 0.0);
        // A stopped ego is never at fault, whatever hits it and however.
        for other in [&behind, &ahead, &alongside] {
            assert_eq!(CollisionClass::of(&e, 0.0, other, 8.0), StoppedEgo);
            assert!(!StoppedEgo.at_fault(false));
        }
        // Driving into a stopped car, from any side, is the ego's fault.
        assert_eq!(CollisionClass::of(&e, 5.0, &ahead, 0.0), StoppedAgent);
        assert_eq!(CollisionClass::of(&e, 5.0, &alongside, 0.01), StoppedAgent);
        assert!(StoppedAgent.at_fault(true));
        // Both moving: rear-ended is not, running into the one ahead is.
        assert_eq!(CollisionClass::of(&e, 5.0, &behind, 8.0), ActiveRear);
        assert!(!ActiveRear.at_fault(false));
        assert_eq!(CollisionClass::of(&e, 8.0, &ahead, 5.0), ActiveFront);
        assert!(ActiveFront.at_fault(true));
        // A side swipe: the ego's fault only where it was not within one lane.
        assert_eq!(CollisionClass::of(&e, 8.0, &alongside, 8.0), ActiveLateral);
        assert!(ActiveLateral.at_fault(false) && !ActiveLateral.at_fault(true));
        // A car behind and to the side (centre 40° off straight back) is lateral, not rear.
        let off = OrientedBox { center: Point::new(100.0 - 3.0, 50.0 + 3.0 * 40f64.to_radians().tan()), ..behind };
        assert!(!is_behind(&e, off.center));
        assert!(is_behind(&e, behind.center));
    }

    #[test]
    fn only_the_first_colliding_row_is_typed() {
        let e = ego();
        let mk = |id: u64, b: OrientedBox| AgentState {
            track_id: id,
            kind: scenarios::AgentKind::Car,
            centroid: b.center,
            yaw_rad: b.yaw,
            extent: scenarios::Extent { length_m: b.length, width_m: b.width },
            velocity_mps: Point::default(),
        };
        let far = mk(1, car(150.0, 50.0, 0.0));
        let behind = mk(2, car(100.0 - 4.5, 50.0, 0.0));
        let ahead = mk(3, car(100.0 + 4.5, 50.0, 0.0));
        assert_eq!(first_collision(&e, &[far.clone(), behind.clone(), ahead.clone()]), Some((CollisionType::Rear, 2)));
        assert_eq!(first_collision(&e, &[far.clone(), ahead, behind]), Some((CollisionType::Front, 3)));
        assert_eq!(first_collision(&e, &[far]), None);
    }
}
