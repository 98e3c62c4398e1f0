//! The RL training environment: the harness's own simulator (the same unicycle, limits,
//! collision typing and log-replayed agents as evaluation, or its reactive agents where the
//! profile asks, [`crate::profile::RlConfig::reactive_agents`]), stepped over many training
//! scenes at once. Episodes are short windows of a scene from random start frames, as
//! DriverGym's.

use harness::agents::{ReactiveIdm, SimulatedAgents};
use harness::kinematics::{unicycle_step, Action, EgoPose, KinematicLimits};
use scenarios::rng::Rng;
use scenarios::Scene;

use crate::observation::{ObsInput, WorldPose};

use harness::reward::{reward_with, Reward};

/// An action of the policy, both parts in [-1, 1]: (steer, accel), scaled by the kinematic limits.
pub type NormalisedAction = [f64; 2];

/// The SI control of a normalised action under `limits`.
pub fn to_control(a: NormalisedAction, limits: &KinematicLimits) -> Action {
    Action {
        yaw_rate_radps: a[0].clamp(-1.0, 1.0) * limits.max_yaw_rate_radps,
        accel_mps2: a[1].clamp(-1.0, 1.0) * limits.max_accel_mps2,
    }
}

/// The normalised action of an SI control (not clipped).
pub fn to_normalised(a: Action, limits: &KinematicLimits) -> NormalisedAction {
    [a.yaw_rate_radps / limits.max_yaw_rate_radps, a.accel_mps2 / limits.max_accel_mps2]
}

/// One running episode.
#[derive(Clone, Debug)]
struct Episode<'a> {
    scene: usize,
    /// Current frame.
    frame: usize,
    /// Steps taken.
    steps: usize,
    ego: EgoPose,
    prev: Option<EgoPose>,
    /// The scene's agents from the start frame on, where they react.
    agents: Option<SimulatedAgents<'a>>,
}

/// What one step of one episode gave.
#[derive(Clone, Copy, Debug)]
pub struct Transition {
    /// Its reward.
    pub reward: Reward,
    /// Whether the episode ended with this step (a time limit: the value after it still counts).
    pub ended: bool,
}

/// Many episodes over the training scenes, stepped together.
pub struct TrainingEnv<'a> {
    scenes: &'a [Scene],
    episodes: Vec<Episode<'a>>,
    episode_steps: usize,
    limits: KinematicLimits,
    rng: Rng,
    /// Share of episodes started off the log, and the perturbation they start with.
    off_log: (f64, crate::samples::Perturbation),
    /// Whether the observations show the route ([`crate::Profile::route`]).
    route: bool,
    /// Whether the other agents react ([`crate::profile::RlConfig::reactive_agents`]).
    reactive: bool,
}

impl<'a> TrainingEnv<'a> {
    /// `envs` episodes of `episode_steps` steps over `scenes`, start frames drawn from `seed`.
    /// Scenes too short for an episode are never drawn.
    pub fn new(
        scenes: &'a [Scene],
        envs: usize,
        episode_steps: usize,
        limits: KinematicLimits,
        seed: u64,
    ) -> Result<Self, crate::TrainError> {
        if !scenes.iter().any(|s| s.frames.len() > episode_steps + 1) {
            return Err(crate::TrainError::Data(format!(
                "no training scene is longer than an episode of {episode_steps} steps"
            )));
        }
        let off_log = (0.0, crate::samples::Perturbation::NONE);
        let mut env = TrainingEnv {
            scenes,
            episodes: Vec::with_capacity(envs),
            episode_steps,
            limits,
            rng: Rng::new(seed),
            off_log,
            route: true,
            reactive: false,
        };
        for _ in 0..envs {
            let e = env.start();
            env.episodes.push(e);
        }
        Ok(env)
    }

    /// The episodes of RL training under `profile` (its RL `envs`, `episode_steps` and
    /// off-log starts with its perturbation) for `seed` over training window `window`
    /// (`scenes`), with the default kinematic limits.
    pub fn for_training(
        scenes: &'a [Scene],
        profile: &crate::Profile,
        seed: u64,
        window: usize,
    ) -> Result<Self, crate::TrainError> {
        let rl = &profile.rl;
        let seed = match window {
            0 => scenarios::rng::mix_seed(&[seed, 0x656e76]),
            k => scenarios::rng::mix_seed(&[seed, 0x656e76, k as u64]),
        };
        let mut env = Self::new(scenes, rl.envs, rl.episode_steps, KinematicLimits::DEFAULT, seed)?;
        env.route = profile.route;
        env.reactive = rl.reactive_agents;
        if rl.off_log_starts > 0.0 {
            env.off_log = (rl.off_log_starts, profile.perturbation);
        }
        if rl.off_log_starts > 0.0 || rl.reactive_agents {
            env.restart_all();
        }
        Ok(env)
    }

    fn start(&mut self) -> Episode<'a> {
        loop {
            let scene = self.rng.below(self.scenes.len());
            let s = &self.scenes[scene];
            let Some(room) = s.frames.len().checked_sub(self.episode_steps + 1).filter(|r| *r > 0) else { continue };
            let frame = self.rng.below(room);
            let (share, perturbation) = self.off_log;
            let agents = self.reactive.then(|| SimulatedAgents::starting_at(s, frame, ReactiveIdm::DEFAULT));
            if share > 0.0 && self.rng.chance(share) {
                let offset = perturbation.draw_offset(&mut self.rng);
                let (ego, prev) = crate::samples::perturbed_ego(s, frame, &offset);
                return Episode { scene, frame, steps: 0, ego, prev, agents };
            }
            let pose = |t: usize| EgoPose::from(&s.frames[t].ego);
            return Episode { scene, frame, steps: 0, ego: pose(frame), prev: frame.checked_sub(1).map(pose), agents };
        }
    }

    /// The same episodes with reactive agents, all started afresh.
    pub fn with_reactive_agents(mut self) -> Self {
        self.reactive = true;
        self.restart_all();
        self
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Whether there are no episodes.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// The time step of episode `k`'s scene, s.
    pub fn dt_s(&self, k: usize) -> f64 {
        self.scenes[self.episodes[k].scene].dt_s
    }

    /// What the observation of every episode is built from (the simulated ego, the agents as
    /// logged or, where they react, as simulated).
    pub fn inputs(&self) -> Vec<ObsInput<'_>> {
        let scenes = &self.scenes;
        self.episodes
            .iter()
            .map(|e| {
                ObsInput::at_frame(
                    &scenes[e.scene],
                    e.frame,
                    WorldPose::of(&e.ego),
                    e.prev.as_ref().map(WorldPose::of),
                    e.ego.speed_mps,
                )
                .with_agents_of(e.agents.as_ref(), e.frame)
                .with_route(self.route)
            })
            .collect()
    }

    /// Executes one normalised action per episode. Returns each step's reward and whether its
    /// episode ended; ended episodes are not restarted until [`TrainingEnv::restart_ended`].
    pub fn step(&mut self, actions: &[NormalisedAction]) -> Vec<Transition> {
        assert_eq!(actions.len(), self.episodes.len(), "one action per episode");
        let limits = self.limits;
        let scenes = &self.scenes;
        let steps = self.episode_steps;
        self.episodes
            .iter_mut()
            .zip(actions)
            .map(|(e, a)| {
                let s = &scenes[e.scene];
                if let Some(agents) = &mut e.agents {
                    agents.step(&e.ego, e.prev.as_ref());
                }
                let next = unicycle_step(e.ego, to_control(*a, &limits), &limits, s.dt_s);
                e.prev = Some(e.ego);
                e.ego = next;
                e.frame += 1;
                e.steps += 1;
                Transition {
                    reward: reward_with(s, e.agents.as_ref(), e.frame, &next),
                    ended: e.steps >= steps || e.frame + 1 >= s.frames.len(),
                }
            })
            .collect()
    }

    /// Starts a new episode in place of each that `ended` marks.
    pub fn restart_ended(&mut self, ended: &[bool]) {
        for (k, _) in ended.iter().enumerate().filter(|(_, e)| **e) {
            self.episodes[k] = self.start();
        }
    }

    /// Starts a new episode everywhere.
    pub fn restart_all(&mut self) {
        let all = vec![true; self.episodes.len()];
        self.restart_ended(&all);
    }
}

#[cfg(test)]
mod tests {
    use scenarios::geometry::wrap_angle;

    use super::*;

    fn scenes() -> Vec<Scene> {
        scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 2).unwrap()
    }

    #[test]
    fn following_the_logged_controls_earns_almost_no_penalty_and_episodes_end_on_time() {
        let scenes = scenes();
        let limits = KinematicLimits::DEFAULT;
        let mut env = TrainingEnv::new(&scenes, 3, 5, limits, 7).unwrap();
        for step in 0..5 {
            // The control that reproduces the log's next speed and heading.
            let actions: Vec<NormalisedAction> = env
                .episodes
                .iter()
                .map(|e| {
                    let s = &scenes[e.scene];
                    let next = &s.frames[e.frame + 1].ego;
                    let dt = s.dt_s;
                    to_normalised(
                        Action {
                            yaw_rate_radps: wrap_angle(next.yaw_rad - e.ego.yaw_rad) / dt,
                            accel_mps2: (next.speed_mps - e.ego.speed_mps) / dt,
                        },
                        &limits,
                    )
                })
                .collect();
            let out = env.step(&actions);
            for t in &out {
                assert!(t.reward.value > -1.5, "step {step}: {:?}", t.reward);
                assert_eq!(t.ended, step == 4);
            }
        }
        let before: Vec<(usize, usize)> = env.episodes.iter().map(|e| (e.scene, e.frame)).collect();
        env.restart_ended(&[true, false, true]);
        assert_eq!(env.episodes[1].steps, 5);
        assert_eq!((env.episodes[1].scene, env.episodes[1].frame), before[1]);
        assert_eq!(env.episodes[0].steps, 0);
    }

    #[test]
    fn off_log_starts_move_the_ego_by_the_perturbation_and_show_its_speed() {
        let scenes = scenes();
        let mut profile = crate::Profile::named("smoke").unwrap();
        profile.rl.envs = 64;
        profile.rl.off_log_starts = 1.0;
        profile.perturbation.speed_std_mps = 1.0;
        let env = TrainingEnv::for_training(&scenes, &profile, 3, 0).unwrap();
        let again = TrainingEnv::for_training(&scenes, &profile, 3, 0).unwrap();
        let mut moved = 0;
        for (e, f) in env.episodes.iter().zip(&again.episodes) {
            assert_eq!(
                (e.scene, e.frame, e.ego.position, e.ego.speed_mps),
                (f.scene, f.frame, f.ego.position, f.ego.speed_mps)
            );
            let log = &scenes[e.scene].frames[e.frame].ego;
            assert!(e.ego.speed_mps >= 0.0);
            if e.ego.position.distance(log.position) > 1e-3 && (e.ego.speed_mps - log.speed_mps).abs() > 1e-3 {
                moved += 1;
            }
            // The previous pose is a step behind at the perturbed speed.
            if let Some(p) = e.prev {
                let step = p.position.distance(e.ego.position);
                assert!((step - p.speed_mps * scenes[e.scene].dt_s).abs() < 1e-9, "{step} vs {}", p.speed_mps);
            }
        }
        assert!(moved > 55, "{moved} of 64 episodes start off the log");
        // With no share, every episode starts on the log.
        profile.rl.off_log_starts = 0.0;
        let on = TrainingEnv::for_training(&scenes, &profile, 3, 0).unwrap();
        for e in &on.episodes {
            assert_eq!(e.ego.position, scenes[e.scene].frames[e.frame].ego.position);
        }
    }

    #[test]
    fn with_reactive_agents_followers_brake_for_a_braking_ego_and_the_observation_shows_them() {
        let s = scenes();
        let limits = KinematicLimits::DEFAULT;
        let brake = |env: &mut TrainingEnv<'_>| {
            let mut hits = 0;
            for _ in 0..60 {
                let actions = vec![[0.0, -1.0]; env.len()];
                hits += env.step(&actions).iter().filter(|t| t.reward.collided).count();
            }
            hits
        };
        let mut logged = TrainingEnv::new(s.as_slice(), 16, 60, limits, 3).unwrap();
        let mut reactive = TrainingEnv::new(s.as_slice(), 16, 60, limits, 3).unwrap().with_reactive_agents();
        let inputs = reactive.inputs();
        let e = &reactive.episodes[0];
        let agents = e.agents.as_ref().expect("reactive episodes carry their agents");
        assert_eq!(inputs[0].agents[0].unwrap(), agents.frame(e.frame));
        drop(inputs);
        let (log_hits, reactive_hits) = (brake(&mut logged), brake(&mut reactive));
        assert!(log_hits > 20, "log-replayed followers run into the braking egos ({log_hits})");
        assert!(reactive_hits * 2 <= log_hits, "reactive {reactive_hits} against log {log_hits}");
    }
}
