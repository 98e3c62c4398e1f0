//! The simplest planners: the log itself, and keeping speed and heading.

use harness::kinematics::Action;
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};

/// Follows the log exactly: the calibration row that shows what perfect imitation scores.
#[derive(Clone, Copy, Debug, Default)]
pub struct LogReplay;

impl Planner for LogReplay {
    fn name(&self) -> &str {
        "log-replay"
    }
    fn deterministic(&self) -> bool {
        true
    }
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Ok(vec![Plan::FollowLog; views.len()])
    }
}

/// Keeps the ego's current speed and heading: no acceleration, no turning.
#[derive(Clone, Copy, Debug, Default)]
pub struct ConstantVelocity;

impl Planner for ConstantVelocity {
    fn name(&self) -> &str {
        "constant-velocity"
    }
    fn deterministic(&self) -> bool {
        true
    }
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Ok(vec![Plan::Action(Action { yaw_rate_radps: 0.0, accel_mps2: 0.0 }); views.len()])
    }
}
