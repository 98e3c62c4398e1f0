//! Closed-loop simulation of a batch of scenes with one planner, in lockstep.
//!
//! Frame 0 of every scene is the log. At each frame t the planner gets one view per active scene
//! and returns one plan each; the plan is executed by the unicycle ([`crate::kinematics`]) to give
//! the ego at t+1, while the other agents replay their log or, with [`AgentMode::Reactive`], react
//! to the ego and each other as they were at frame t ([`crate::agents`]). A scene runs to its last frame, with
//! no interventions or resets. A planner that returns a non-finite plan, the wrong number of
//! plans, an error, panics, or takes longer than the step budget fails the scenes concerned with
//! the reason recorded; the other scenes go on.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use scenarios::Scene;

use crate::agents::{AgentMode, ReactiveIdm, SimulatedAgents};
use crate::kinematics::{inverse_dynamics, unicycle_step, Action, EgoPose, KinematicLimits, LocalPose};
use crate::metrics::{score_with, FrameMetrics, SceneMetrics};
use crate::planner::{EgoView, Plan, Planner, SceneInfo};

/// How the simulator runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimConfig {
    /// Limits of the ego's unicycle.
    pub limits: KinematicLimits,
    /// Longest a planner may take for one lockstep call (all active scenes).
    pub step_budget: Duration,
    /// Whether planners see the route and goal ([`EgoView::route`]); off is the paper's input.
    pub route: bool,
    /// Whether the other agents replay their log (the paper's setting) or react.
    pub agents: AgentMode,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            limits: KinematicLimits::DEFAULT,
            step_budget: Duration::from_secs(10),
            route: true,
            agents: AgentMode::Log,
        }
    }
}

/// The closed-loop result of one scene.
#[derive(Clone, Debug)]
pub struct SceneRun {
    /// Index of the scene in its set.
    pub scene_index: usize,
    /// Scene id.
    pub scene_id: String,
    /// Simulated ego, one pose per simulated frame from frame 0.
    pub poses: Vec<EgoPose>,
    /// Why the scene stopped early, if it did.
    pub error: Option<String>,
    /// Per-frame metrics.
    pub frames: Vec<FrameMetrics>,
    /// Scene metrics (over the simulated frames).
    pub metrics: SceneMetrics,
}

/// A plan the simulator cannot execute: the scene ends there as a planner error.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BadPlan {
    /// A trajectory without poses.
    #[error("empty trajectory")]
    EmptyTrajectory,
    /// A trajectory whose first pose is not finite.
    #[error("non-finite trajectory point {0:?}")]
    NonFinitePose(LocalPose),
    /// An action that is not finite.
    #[error("non-finite action {0:?}")]
    NonFiniteAction(Action),
}

/// Executes one plan from `state`.
pub fn apply_plan(
    plan: &Plan,
    state: EgoPose,
    log_next: EgoPose,
    limits: &KinematicLimits,
    dt: f64,
) -> Result<EgoPose, BadPlan> {
    let action = match plan {
        Plan::FollowLog => return Ok(log_next),
        Plan::Action(a) => *a,
        Plan::Trajectory(poses) => {
            let first = poses.first().ok_or(BadPlan::EmptyTrajectory)?;
            if !(first.x.is_finite() && first.y.is_finite() && first.yaw_rad.is_finite()) {
                return Err(BadPlan::NonFinitePose(*first));
            }
            inverse_dynamics(*first, state.speed_mps, dt)
        }
    };
    let Action { yaw_rate_radps, accel_mps2 } = action;
    if !(yaw_rate_radps.is_finite() && accel_mps2.is_finite()) {
        return Err(BadPlan::NonFiniteAction(action));
    }
    Ok(unicycle_step(state, action, limits, dt))
}

fn panic_text(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Simulates `scenes` (with their indices in the set) in lockstep with `planner` and `seed`, then
/// scores them: [`step_lockstep`] followed by [`Stepped::score`].
/// `progress` is called after each frame with the number of scene-frames simulated so far.
pub fn simulate(
    planner: &mut dyn Planner,
    scenes: &[(usize, &Scene)],
    seed: u64,
    config: &SimConfig,
    progress: impl FnMut(usize),
) -> Vec<SceneRun> {
    step_lockstep(planner, scenes, seed, config, progress).score()
}

/// The scenes of one [`simulate`] call driven to their end (or their error), not yet scored: the
/// simulator's half of the work, kept apart so that `bench perf` can time it without the metrics.
pub struct Stepped<'a, 's> {
    scenes: &'a [(usize, &'s Scene)],
    poses: Vec<Vec<EgoPose>>,
    errors: Vec<Option<String>>,
    worlds: Vec<Option<SimulatedAgents<'s>>>,
}

/// The lockstep of [`simulate`]: every scene stepped with `planner`'s plans (and its agents, where
/// they react) to its last frame, nothing scored.
pub fn step_lockstep<'a, 's>(
    planner: &mut dyn Planner,
    scenes: &'a [(usize, &'s Scene)],
    seed: u64,
    config: &SimConfig,
    mut progress: impl FnMut(usize),
) -> Stepped<'a, 's> {
    let infos: Vec<SceneInfo> = scenes.iter().map(|(_, s)| SceneInfo::of(s).with_route(config.route)).collect();
    let mut poses: Vec<Vec<EgoPose>> = scenes
        .iter()
        .map(|(_, s)| {
            let mut poses = Vec::with_capacity(s.frames.len());
            poses.push(EgoPose::from(&s.frames[0].ego));
            poses
        })
        .collect();
    let mut errors: Vec<Option<String>> = vec![None; scenes.len()];
    let mut worlds: Vec<Option<SimulatedAgents>> = scenes
        .iter()
        .map(|(_, s)| (config.agents == AgentMode::Reactive).then(|| SimulatedAgents::new(s, ReactiveIdm::DEFAULT)))
        .collect();
    if let Err(e) = catch_unwind(AssertUnwindSafe(|| planner.reset(&infos, seed)))
        .map_err(panic_text)
        .and_then(|r| r.map_err(|e| e.to_string()))
    {
        errors.iter_mut().for_each(|x| *x = Some(format!("reset: {e}")));
    }
    let longest = scenes.iter().map(|(_, s)| s.frames.len()).max().unwrap_or(0);
    let mut done = 0;
    for t in 0..longest.saturating_sub(1) {
        let active: Vec<usize> =
            (0..scenes.len()).filter(|&k| errors[k].is_none() && t + 1 < scenes[k].1.frames.len()).collect();
        if active.is_empty() {
            break;
        }
        let views: Vec<EgoView<'_>> = active
            .iter()
            .map(|&k| {
                EgoView::new(scenes[k].1, k, t, &poses[k]).with_route(config.route).with_agents(worlds[k].as_ref())
            })
            .collect();
        let started = Instant::now();
        let answer = catch_unwind(AssertUnwindSafe(|| planner.plan(&views)));
        let took = started.elapsed();
        drop(views);
        let plans = match answer {
            Err(p) => Err(format!("panicked at frame {t}: {}", panic_text(p))),
            Ok(Err(e)) => Err(format!("frame {t}: {e}")),
            Ok(Ok(plans)) if plans.len() != active.len() => {
                Err(format!("frame {t}: {} plans for {} scenes", plans.len(), active.len()))
            }
            Ok(Ok(_)) if took > config.step_budget => Err(format!(
                "frame {t}: took {:.3} s, over the step budget of {:.3} s",
                took.as_secs_f64(),
                config.step_budget.as_secs_f64()
            )),
            Ok(Ok(plans)) => Ok(plans),
        };
        match plans {
            Err(reason) => active.iter().for_each(|&k| errors[k] = Some(reason.clone())),
            Ok(plans) => {
                for (&k, plan) in active.iter().zip(&plans) {
                    let s = scenes[k].1;
                    let log_next = EgoPose::from(&s.frames[t + 1].ego);
                    match apply_plan(plan, poses[k][t], log_next, &config.limits, s.dt_s) {
                        Ok(next) => {
                            if let Some(world) = &mut worlds[k] {
                                world.step(&poses[k][t], t.checked_sub(1).map(|p| &poses[k][p]));
                            }
                            poses[k].push(next)
                        }
                        Err(reason) => errors[k] = Some(format!("frame {t}: {reason}")),
                    }
                }
            }
        }
        done += active.len();
        progress(done);
    }
    let planner_name = planner.name().to_string();
    if errors.iter().any(Option::is_some) {
        tracing::warn!("planner {planner_name}: {} scene(s) failed", errors.iter().flatten().count());
    }
    Stepped { scenes, poses, errors, worlds }
}

impl Stepped<'_, '_> {
    /// Every scene's metrics against its simulated ego (and its agents as simulated), in
    /// parallel over the scenes: the runs [`simulate`] returns.
    pub fn score(self) -> Vec<SceneRun> {
        let Stepped { scenes, poses, errors, worlds } = self;
        scenes
            .par_iter()
            .zip(poses.into_par_iter())
            .zip(errors.into_par_iter())
            .zip(worlds.into_par_iter())
            .map(|((((index, scene), poses), error), world)| {
                let (frames, metrics) = score_with(scene, world.as_ref(), &poses);
                SceneRun { scene_index: *index, scene_id: scene.id.clone(), poses, error, frames, metrics }
            })
            .collect()
    }
}
