//! `idm` with the route and without it (`--route off`) on the first held-out scenes: the route
//! takes it the logged ego's way through junctions, and hidden, it is the paper's input again.

use harness::runner::{simulate, SimConfig};
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use scenarios::generated::Split;
use scenarios::SceneSet;

fn d2r(route: bool, scenes: &[scenarios::Scene]) -> (usize, f64) {
    let indexed: Vec<(usize, &scenarios::Scene)> = scenes.iter().enumerate().collect();
    let mut idm = planners::create("idm").unwrap();
    let runs = simulate(idm.as_mut(), &indexed, 0, &SimConfig { route, ..SimConfig::default() }, |_| {});
    assert!(runs.iter().all(|r| r.error.is_none()));
    let fails = runs.iter().filter(|r| r.metrics.d2r_fail).count();
    (fails, runs.iter().map(|r| r.metrics.d2r_mean_m).sum::<f64>() / runs.len() as f64)
}

#[test]
fn the_route_keeps_idm_on_the_logged_path() {
    let scenes = SceneSet::generated(Split::Heldout, Some(12)).load_all().unwrap();
    let (with, mean_with) = d2r(true, &scenes);
    let (without, mean_without) = d2r(false, &scenes);
    assert!(with < without, "D2R failures: {with} with the route, {without} without");
    assert!(mean_with < 0.5 * mean_without, "mean D2R: {mean_with:.2} m with the route, {mean_without:.2} m without");
}

/// Records what each view and reset shows of the route and goal.
struct Peek {
    seen: Vec<(usize, bool)>,
    reset_routes: Vec<usize>,
}

impl Planner for Peek {
    fn name(&self) -> &str {
        "peek"
    }
    fn reset(&mut self, scenes: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        self.reset_routes = scenes.iter().map(|s| s.route.len() + s.goal.is_some() as usize).collect();
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        self.seen.extend(views.iter().map(|v| (v.route().len(), v.goal().is_some())));
        Ok(views.iter().map(|_| Plan::FollowLog).collect())
    }
}

#[test]
fn route_off_hides_the_route_and_the_goal_from_views_and_resets() {
    let scenes = SceneSet::generated(Split::Heldout, Some(1)).load_all().unwrap();
    let indexed: Vec<(usize, &scenarios::Scene)> = scenes.iter().enumerate().collect();
    for route in [true, false] {
        let mut p = Peek { seen: vec![], reset_routes: vec![] };
        simulate(&mut p, &indexed, 0, &SimConfig { route, ..SimConfig::default() }, |_| {});
        let shown = p.seen.iter().all(|&(n, goal)| n > 0 && goal) && p.reset_routes[0] > 1;
        let hidden = p.seen.iter().all(|&(n, goal)| n == 0 && !goal) && p.reset_routes[0] == 0;
        assert!(if route { shown } else { hidden }, "route {route}: {:?}", &p.seen[..3]);
    }
    // The goal is the logged ego's last pose.
    let history = [harness::kinematics::EgoPose {
        position: scenes[0].frames[0].ego.position,
        yaw_rad: scenes[0].frames[0].ego.yaw_rad,
        speed_mps: scenes[0].frames[0].ego.speed_mps,
    }];
    let goal = EgoView::new(&scenes[0], 0, 0, &history).goal().unwrap();
    assert_eq!(goal.position, scenes[0].frames.last().unwrap().ego.position);
}
