//! The reward of the RL planners (the paper's Table I), beside the metrics it mirrors: the
//! distance and heading error to the logged ego, and a collision, at one simulated frame. The RL
//! training environment of `learned` and its closed-loop validation both use it.

use scenarios::geometry::wrap_angle;
use scenarios::Scene;

use crate::agents::SimulatedAgents;
use crate::collision::first_collision_in;
use crate::kinematics::EgoPose;

/// Distance beyond which the reward's distance term stops growing, m (the paper's 20).
pub const DISTANCE_CLIP_M: f64 = 20.0;

/// Weight of each collision in the reward (the paper's 20 for front, side and rear).
pub const COLLISION_WEIGHT: f64 = 20.0;

/// The reward of one step and what it is made of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reward {
    /// The reward.
    pub value: f64,
    /// Distance to the logged ego, m.
    pub distance_m: f64,
    /// Whether the ego box met an agent.
    pub collided: bool,
}

/// The reward of the paper's Table I for one simulated frame: −min(d, 20) − |yaw error| − 20·collision,
/// with d the distance to the logged ego of the same frame and the collision tested against the
/// agents of that same frame (not the episode's first frame, as the authors' code does).
pub fn reward(scene: &Scene, frame: usize, ego: &EgoPose) -> Reward {
    reward_with(scene, None, frame, ego)
}

/// [`reward`] with the collision tested against reactive agents (`agents`, simulated at least to
/// `frame`), or the log's where `None`.
pub fn reward_with(scene: &Scene, agents: Option<&SimulatedAgents<'_>>, frame: usize, ego: &EgoPose) -> Reward {
    let log = &scene.frames[frame].ego;
    let distance_m = ego.position.distance(log.position);
    let yaw_error_rad = wrap_angle(ego.yaw_rad - log.yaw_rad).abs();
    let footprint = scene.ego_extent.at(ego.position, ego.yaw_rad);
    let collided = match agents {
        Some(a) => first_collision_in(&footprint, a.frame(frame), a.frame_columns(frame)),
        None => first_collision_in(&footprint, &scene.frames[frame].agents, scene.frame_columns(frame)),
    }
    .is_some();
    Reward {
        value: -distance_m.min(DISTANCE_CLIP_M) - yaw_error_rad - if collided { COLLISION_WEIGHT } else { 0.0 },
        distance_m,
        collided,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenes() -> Vec<Scene> {
        scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 2).unwrap()
    }

    #[test]
    fn the_reward_clips_distance_and_charges_collisions_at_the_current_frame() {
        let scenes = scenes();
        let s = &scenes[0];
        let e = &s.frames[10].ego;
        let on_log = EgoPose::from(e);
        let r = reward(s, 10, &on_log);
        assert_eq!(r.distance_m, 0.0);
        let far = EgoPose { position: e.position + scenarios::Point::new(500.0, 0.0), ..on_log };
        let rf = reward(s, 10, &far);
        assert!((rf.value + DISTANCE_CLIP_M).abs() < 1e-9 || rf.collided, "{rf:?}");
        // Put the ego on top of an agent of frame 10: a collision costs 20.
        if let Some(a) = s.frames[10].agents.first() {
            let on_agent = EgoPose { position: a.centroid, yaw_rad: a.yaw_rad, speed_mps: 0.0 };
            let rc = reward(s, 10, &on_agent);
            assert!(rc.collided);
            let d = rc.distance_m.min(DISTANCE_CLIP_M);
            let yaw = wrap_angle(a.yaw_rad - e.yaw_rad).abs();
            assert!((rc.value - (-d - yaw - COLLISION_WEIGHT)).abs() < 1e-9);
        }
    }
}
