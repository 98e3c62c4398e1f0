//! A planner crate of its own, outside `planners/`: it depends on `harness` for the `Planner`
//! trait and nothing else is needed. `CruiseControl` holds the lane it starts on at a cruise
//! speed, slowing for the agent ahead; [`registry`] adds it by name to bench's registry
//! (`planners::Registry::with`). It builds without libtorch: bench's `planners` crate without its
//! `learned` feature.

use harness::kinematics::{to_local, Action};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};

/// Name under which the planner is registered.
pub const NAME: &str = "cruise-control";

/// Keeps a cruise speed along the current lane, with a time gap to the agent ahead.
pub struct CruiseControl {
    /// Cruise speed, m/s.
    pub cruise_mps: f64,
    /// Time gap kept to the agent ahead, s.
    pub time_gap_s: f64,
}

impl Default for CruiseControl {
    fn default() -> Self {
        CruiseControl { cruise_mps: 10.0, time_gap_s: 2.0 }
    }
}

impl Planner for CruiseControl {
    fn name(&self) -> &str {
        NAME
    }

    fn reset(&mut self, _scenes: &[SceneInfo], _seed: u64) -> Result<(), PlannerError> {
        Ok(())
    }

    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Ok(views
            .iter()
            .map(|v| {
                let ego = v.ego();
                let heading = scenarios::Point::from_heading(ego.yaw_rad);
                // The nearest agent ahead within a lane's width.
                let gap = v
                    .agents()
                    .iter()
                    .filter_map(|a| {
                        let d = a.centroid - ego.position;
                        let (along, across) = (d.dot(heading), heading.cross(d));
                        (along > 0.0 && across.abs() < 1.8)
                            .then(|| along - 0.5 * (a.extent.length_m + v.ego_extent().length_m))
                    })
                    .fold(f64::INFINITY, f64::min);
                let target = if gap.is_finite() {
                    self.cruise_mps.min((gap - 2.0).max(0.0) / self.time_gap_s)
                } else {
                    self.cruise_mps
                };
                // Pure pursuit towards a point of the aligned lane a second ahead.
                let yaw_rate = v
                    .map()
                    .aligned_lane(ego.position, ego.yaw_rad, 5.0)
                    .map(|lane| &v.map().lane(lane).centerline)
                    .filter(|line| line.len() >= 2)
                    .map(|line| {
                        let path = scenarios::geometry::Path::new(line.clone());
                        let (s, _) = path.project(ego.position);
                        let ahead = path.pose_at(s + ego.speed_mps.max(4.0), 0);
                        let local = to_local(ego, ahead.position, ahead.heading);
                        let curvature = 2.0 * local.y / (local.x * local.x + local.y * local.y).max(1.0);
                        curvature * ego.speed_mps.max(1.0)
                    })
                    .unwrap_or(0.0);
                let accel = ((target - ego.speed_mps) / 2.0).clamp(-4.0, 1.5);
                Plan::Action(Action { yaw_rate_radps: yaw_rate, accel_mps2: accel })
            })
            .collect())
    }
}

/// bench's registry with this crate's planner added by name, next to bench's own.
pub fn registry() -> planners::Registry {
    planners::Registry::builtin(&planners::Settings::default()).expect("the default settings are valid").with(
        NAME,
        "holds its lane at a cruise speed, with a time gap to the agent ahead",
        || Ok(Box::new(CruiseControl::default())),
    )
}
