//! The ego's motion model: a unicycle with clipped yaw rate and acceleration, and the paper's
//! inverse dynamics that turns a planned trajectory into the action that model executes.
//!
//! Every planner is executed by this one model with the same limits. Actions are in SI
//! (`yaw_rate_radps`, `accel_mps2`); l5kit's per-step units are converted here and nowhere else.

use scenarios::geometry::{wrap_angle, Point};
use serde::{Deserialize, Serialize};

/// The ego's state in the world frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EgoPose {
    /// Centre of the ego box, m.
    pub position: Point,
    /// Heading, rad.
    pub yaw_rad: f64,
    /// Signed speed along the heading, m/s.
    pub speed_mps: f64,
}

impl From<&scenarios::EgoState> for EgoPose {
    /// The logged ego of a frame as a pose of the simulator.
    fn from(e: &scenarios::EgoState) -> Self {
        EgoPose { position: e.position, yaw_rad: e.yaw_rad, speed_mps: e.speed_mps }
    }
}

/// A control for one step: how fast to turn and how hard to accelerate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// Yaw rate ("steer"), rad/s.
    pub yaw_rate_radps: f64,
    /// Longitudinal acceleration, m/s².
    pub accel_mps2: f64,
}

/// A pose relative to the ego at the current frame (x forward, y left), m and rad.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocalPose {
    /// Forward, m.
    pub x: f64,
    /// Left, m.
    pub y: f64,
    /// Heading relative to the ego's, rad.
    pub yaw_rad: f64,
}

/// Limits of the unicycle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KinematicLimits {
    /// Largest |yaw rate|, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Largest |acceleration|, m/s².
    pub max_accel_mps2: f64,
    /// Whether braking may carry the speed below zero (l5kit does not clamp it).
    pub allow_reverse: bool,
}

impl KinematicLimits {
    /// The default: l5kit's 45°/s yaw rate, the 6 m/s² its code comment intends, and braking
    /// that stops the car rather than driving it backwards.
    pub const DEFAULT: KinematicLimits =
        KinematicLimits { max_yaw_rate_radps: std::f64::consts::FRAC_PI_4, max_accel_mps2: 6.0, allow_reverse: false };
    /// l5kit parity: its per-step bounds taken literally at 10 Hz — 0.1·45° per step and
    /// 0.6 m/step² (60 m/s², because its velocity is in metres per step).
    pub const L5KIT_PARITY: KinematicLimits =
        KinematicLimits { max_yaw_rate_radps: std::f64::consts::FRAC_PI_4, max_accel_mps2: 60.0, allow_reverse: true };
    /// The names of the limits sets, for `bench run --kinematics`.
    pub const NAMES: [&'static str; 2] = ["default", "l5kit"];

    /// The limits called `name`: `default` ([`Self::DEFAULT`]) or `l5kit` ([`Self::L5KIT_PARITY`]).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "default" => Some(Self::DEFAULT),
            "l5kit" => Some(Self::L5KIT_PARITY),
            _ => None,
        }
    }
}

impl Default for KinematicLimits {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// One unicycle step: yaw ← yaw + ω·dt, v ← v + a·dt, position ← position + v·dt·(cos, sin)(yaw),
/// with ω and a clipped to `limits`. Without `allow_reverse`, braking stops at zero speed (a
/// deliberate reverse, a negative speed already, is kept).
pub fn unicycle_step(state: EgoPose, action: Action, limits: &KinematicLimits, dt: f64) -> EgoPose {
    let w = action.yaw_rate_radps.clamp(-limits.max_yaw_rate_radps, limits.max_yaw_rate_radps);
    let a = action.accel_mps2.clamp(-limits.max_accel_mps2, limits.max_accel_mps2);
    let yaw = wrap_angle(state.yaw_rad + w * dt);
    let mut v = state.speed_mps + a * dt;
    if !limits.allow_reverse && state.speed_mps >= 0.0 && v < 0.0 {
        v = 0.0;
    }
    EgoPose { position: state.position + Point::from_heading(yaw) * (v * dt), yaw_rad: yaw, speed_mps: v }
}

/// The paper's inverse dynamics: the action that heads toward the first planned waypoint
/// (x, y, yaw) one step ahead. steer = yaw of the waypoint (per step), and the new speed is
/// η·‖(x, y)‖/dt with η = sign(x·cos(yaw)), so accel = (η·‖(x, y)‖/dt − v)/dt.
pub fn inverse_dynamics(first: LocalPose, speed_mps: f64, dt: f64) -> Action {
    let eta = if first.x * first.yaw_rad.cos() < 0.0 { -1.0 } else { 1.0 };
    let target_speed = eta * first.x.hypot(first.y) / dt;
    Action { yaw_rate_radps: first.yaw_rad / dt, accel_mps2: (target_speed - speed_mps) / dt }
}

/// A world pose seen from the ego: the inverse of placing a [`LocalPose`].
pub fn to_local(ego: &EgoPose, p: Point, yaw_rad: f64) -> LocalPose {
    LocalFrame::of(ego).pose(p, yaw_rad)
}

/// The ego's frame with its rotation computed once, for seeing many world points from one pose
/// (an observation turns hundreds); the same numbers as [`to_local`].
#[derive(Clone, Copy, Debug)]
pub struct LocalFrame {
    origin: Point,
    yaw_rad: f64,
    sin: f64,
    cos: f64,
}

impl LocalFrame {
    /// The frame of `ego`.
    pub fn of(ego: &EgoPose) -> Self {
        Self::new(ego.position, ego.yaw_rad)
    }

    /// The frame with its origin at `origin`, x along heading `yaw_rad`.
    pub fn new(origin: Point, yaw_rad: f64) -> Self {
        let (sin, cos) = yaw_rad.sin_cos();
        LocalFrame { origin, yaw_rad, sin, cos }
    }

    /// Where `p` is in the frame (x forward, y left).
    pub fn point(&self, p: Point) -> Point {
        let d = p - self.origin;
        Point::new(self.cos * d.x + self.sin * d.y, -self.sin * d.x + self.cos * d.y)
    }

    /// The pose at `p` heading `yaw_rad`, in the frame.
    pub fn pose(&self, p: Point, yaw_rad: f64) -> LocalPose {
        let l = self.point(p);
        LocalPose { x: l.x, y: l.y, yaw_rad: wrap_angle(yaw_rad - self.yaw_rad) }
    }
}

/// A pose relative to the ego, placed in the world.
pub fn to_world(ego: &EgoPose, local: LocalPose) -> (Point, f64) {
    let (s, c) = ego.yaw_rad.sin_cos();
    (
        ego.position + Point::new(c * local.x - s * local.y, s * local.x + c * local.y),
        wrap_angle(ego.yaw_rad + local.yaw_rad),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unicycle_moves_along_the_new_heading_with_clipped_controls() {
        let s = EgoPose { position: Point::new(10.0, -5.0), yaw_rad: 0.0, speed_mps: 10.0 };
        let n = unicycle_step(s, Action { yaw_rate_radps: 0.5, accel_mps2: 2.0 }, &KinematicLimits::DEFAULT, 0.1);
        assert!((n.yaw_rad - 0.05).abs() < 1e-12);
        assert!((n.speed_mps - 10.2).abs() < 1e-12);
        assert!((n.position.x - (10.0 + 1.02 * 0.05f64.cos())).abs() < 1e-12);
        assert!((n.position.y - (-5.0 + 1.02 * 0.05f64.sin())).abs() < 1e-12);
        let c = unicycle_step(s, Action { yaw_rate_radps: 9.0, accel_mps2: -100.0 }, &KinematicLimits::DEFAULT, 0.1);
        assert!((c.yaw_rad - std::f64::consts::FRAC_PI_4 * 0.1).abs() < 1e-12);
        assert!((c.speed_mps - 9.4).abs() < 1e-12);
        let p =
            unicycle_step(s, Action { yaw_rate_radps: 0.0, accel_mps2: -100.0 }, &KinematicLimits::L5KIT_PARITY, 0.1);
        assert!((p.speed_mps - 4.0).abs() < 1e-12, "parity allows 0.6 m/step² = 6 m/s per step");
    }

    #[test]
    fn inverse_dynamics_reaches_a_waypoint_straight_ahead() {
        let s = EgoPose { position: Point::new(0.0, 0.0), yaw_rad: 0.3, speed_mps: 5.0 };
        let wp = LocalPose { x: 0.8, y: 0.0, yaw_rad: 0.0 };
        let a = inverse_dynamics(wp, s.speed_mps, 0.1);
        assert!((a.accel_mps2 - 30.0).abs() < 1e-9);
        let n = unicycle_step(s, a, &KinematicLimits::L5KIT_PARITY, 0.1);
        let (target, _) = to_world(&s, wp);
        assert!(n.position.distance(target) < 1e-9);
        let back = inverse_dynamics(LocalPose { x: -0.5, y: 0.0, yaw_rad: 0.0 }, 0.0, 0.1);
        assert!((back.accel_mps2 + 50.0).abs() < 1e-9, "reversing waypoints give a negative speed");
        let stopped = EgoPose { speed_mps: 0.2, ..s };
        let brake = Action { yaw_rate_radps: 0.0, accel_mps2: -6.0 };
        assert_eq!(unicycle_step(stopped, brake, &KinematicLimits::DEFAULT, 0.1).speed_mps, 0.0);
        assert!(unicycle_step(stopped, brake, &KinematicLimits::L5KIT_PARITY, 0.1).speed_mps < 0.0);
        let local = to_local(&s, Point::new(1.0, 2.0), 1.0);
        let (p, yaw) = to_world(&s, local);
        assert!(p.distance(Point::new(1.0, 2.0)) < 1e-12 && (yaw - 1.0).abs() < 1e-12);
    }
}
