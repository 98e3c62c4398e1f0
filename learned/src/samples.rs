//! Training samples from logged scenes: the observation at a frame, the logged future of the ego
//! in that frame (open-loop targets), ChauffeurNet-style perturbation, and the timelines that the
//! BPTT unroll re-expresses in each new ego frame.

use harness::kinematics::{to_local, EgoPose};
use scenarios::rng::Rng;
use scenarios::{Point, Scene};

use crate::observation::{
    select_agents, ObsInput, ObservationBatch, WorldPose, AGENTS, AGENT_FRAMES, CROSSWALKS, FEATURES, FIRST_LANE,
    LANES, POINTS,
};

/// A training sample: a frame of a scene that has the previous frame and `future` frames after it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SampleRef {
    /// Index of the scene in the training list.
    pub scene: usize,
    /// Frame index.
    pub frame: usize,
}

/// Every usable frame of `scenes` for a horizon of `future` steps.
pub fn sample_refs(scenes: &[Scene], future: usize) -> Vec<SampleRef> {
    let mut out = Vec::new();
    for (s, scene) in scenes.iter().enumerate() {
        for t in 1..scene.frames.len().saturating_sub(future) {
            out.push(SampleRef { scene: s, frame: t });
        }
    }
    out
}

/// ChauffeurNet / l5kit perturbation of the current ego pose: Gaussian offsets with these
/// standard deviations, applied with probability `probability`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Perturbation {
    /// Lateral offset std, m (l5kit 0.5).
    pub lateral_std_m: f64,
    /// Longitudinal offset std, m (l5kit 1.5).
    pub longitudinal_std_m: f64,
    /// Yaw offset std, rad (l5kit π/6).
    pub yaw_std_rad: f64,
    /// Chance that a sample is perturbed (l5kit 0.5).
    pub probability: f64,
}

impl Perturbation {
    /// The values of the paper and l5kit.
    pub const PAPER: Perturbation = Perturbation {
        lateral_std_m: 0.5,
        longitudinal_std_m: 1.5,
        yaw_std_rad: std::f64::consts::FRAC_PI_6,
        probability: 0.5,
    };
    /// No perturbation.
    pub const NONE: Perturbation =
        Perturbation { lateral_std_m: 0.0, longitudinal_std_m: 0.0, yaw_std_rad: 0.0, probability: 0.0 };

    /// Draws the offset (longitudinal m, lateral m, yaw rad) of one sample.
    pub fn draw(&self, rng: &mut Rng) -> (f64, f64, f64) {
        if self.probability <= 0.0 || !rng.chance(self.probability) {
            return (0.0, 0.0, 0.0);
        }
        (rng.normal() * self.longitudinal_std_m, rng.normal() * self.lateral_std_m, rng.normal() * self.yaw_std_rad)
    }
}

fn log_pose(scene: &Scene, t: usize) -> WorldPose {
    let e = &scene.frames[t].ego;
    WorldPose { x: e.position.x, y: e.position.y, yaw_rad: e.yaw_rad }
}

fn ego(p: WorldPose) -> EgoPose {
    EgoPose { position: Point::new(p.x, p.y), yaw_rad: p.yaw_rad, speed_mps: 0.0 }
}

/// Open-loop samples: observations and the ego's future (x, y, yaw) in the ego frame.
pub struct OpenLoopBatch {
    /// The observations.
    pub obs: ObservationBatch,
    /// `[len, future, 3]` f32: the logged (or, perturbed, recovering) future poses.
    pub targets: Vec<f32>,
    /// Future steps per sample.
    pub future: usize,
}

/// The current ego pose moved by an offset (longitudinal, lateral, yaw) in its own frame.
fn offset_pose(p: WorldPose, (lon, lat, dyaw): (f64, f64, f64)) -> WorldPose {
    let (s, c) = p.yaw_rad.sin_cos();
    WorldPose { x: p.x + c * lon - s * lat, y: p.y + s * lon + c * lat, yaw_rad: p.yaw_rad + dyaw }
}

/// Builds the open-loop batch of `refs`. A perturbed sample moves the current ego pose by its
/// offset and the targets recover to the log: the offset shrinks linearly to zero over the
/// horizon (future pose k gets (1 − k/future) of it). l5kit fits an Ackermann trajectory by bounded
/// least squares instead; both end on the log with a smooth recovery.
pub fn open_loop_batch(
    scenes: &[Scene],
    refs: &[SampleRef],
    future: usize,
    offsets: &[(f64, f64, f64)],
) -> OpenLoopBatch {
    assert_eq!(refs.len(), offsets.len());
    let inputs: Vec<ObsInput<'_>> = refs
        .iter()
        .zip(offsets)
        .map(|(r, off)| {
            let scene = &scenes[r.scene];
            let mut input = ObsInput::from_log(scene, r.frame);
            input.ego = offset_pose(input.ego, *off);
            input
        })
        .collect();
    let obs = ObservationBatch::build(&inputs);
    let mut targets = Vec::with_capacity(refs.len() * future * 3);
    for (r, &(lon, lat, dyaw)) in refs.iter().zip(offsets) {
        let scene = &scenes[r.scene];
        let now = ego(offset_pose(log_pose(scene, r.frame), (lon, lat, dyaw)));
        for k in 1..=future {
            let w = 1.0 - k as f64 / future as f64;
            let p = offset_pose(log_pose(scene, r.frame + k), (lon * w, lat * w, dyaw * w));
            let l = to_local(&now, Point::new(p.x, p.y), p.yaw_rad);
            targets.extend([l.x as f32, l.y as f32, l.yaw_rad as f32]);
        }
    }
    OpenLoopBatch { obs, targets, future }
}

/// What the BPTT unroll needs of one sample, all in the frame of the ego at t0.
pub struct UnrollBatch {
    /// The observation at t0 (its static elements and types are kept through the unroll).
    pub obs: ObservationBatch,
    /// `[len, AGENTS, 3 + future, 3]`: the chosen agents at frames t0−3 … t0+future (oldest first).
    pub agents: Vec<f32>,
    /// `[len, AGENTS, 3 + future]`: their availability.
    pub agents_avail: Vec<f32>,
    /// `[len, 3]`: the logged ego at t0 − 1 (x, y, yaw).
    pub ego_prev: Vec<f32>,
    /// `[len]`: 1 where t0 − 1 exists.
    pub ego_prev_avail: Vec<f32>,
    /// `[len, future, 3]`: the logged ego at t0+1 … t0+future.
    pub targets: Vec<f32>,
    /// Future steps.
    pub future: usize,
}

/// Builds the unroll batch of `refs` (no perturbation: the unroll itself leaves the log).
pub fn unroll_batch(scenes: &[Scene], refs: &[SampleRef], future: usize) -> UnrollBatch {
    let inputs: Vec<ObsInput<'_>> = refs.iter().map(|r| ObsInput::from_log(&scenes[r.scene], r.frame)).collect();
    let obs = ObservationBatch::build(&inputs);
    let frames = AGENT_FRAMES - 1 + future;
    let mut agents = vec![0f32; refs.len() * AGENTS * frames * 3];
    let mut agents_avail = vec![0f32; refs.len() * AGENTS * frames];
    let mut ego_prev = vec![0f32; refs.len() * 3];
    let mut ego_prev_avail = vec![0f32; refs.len()];
    let mut targets = Vec::with_capacity(refs.len() * future * 3);
    for (i, (r, input)) in refs.iter().zip(&inputs).enumerate() {
        let scene = &scenes[r.scene];
        let now = ego(input.ego);
        let chosen = select_agents(input.ego, &input.agents);
        for (j, (id, _)) in chosen.iter().enumerate() {
            for k in 0..frames {
                // Timeline slot k is frame t0 − 3 + k.
                let Some(f) = (r.frame + k).checked_sub(AGENT_FRAMES - 1) else { continue };
                let Some(a) = scene.frames.get(f).and_then(|fr| fr.agents.iter().find(|a| a.track_id == *id)) else {
                    continue;
                };
                let l = to_local(&now, a.centroid, a.yaw_rad);
                let at = (i * AGENTS + j) * frames + k;
                agents[at * 3..at * 3 + 3].copy_from_slice(&[l.x as f32, l.y as f32, l.yaw_rad as f32]);
                agents_avail[at] = 1.0;
            }
        }
        if let Some(p) = input.ego_prev {
            let l = to_local(&now, Point::new(p.x, p.y), p.yaw_rad);
            ego_prev[i * 3..i * 3 + 3].copy_from_slice(&[l.x as f32, l.y as f32, l.yaw_rad as f32]);
            ego_prev_avail[i] = 1.0;
        }
        for k in 1..=future {
            let p = log_pose(scene, r.frame + k);
            let l = to_local(&now, Point::new(p.x, p.y), p.yaw_rad);
            targets.extend([l.x as f32, l.y as f32, l.yaw_rad as f32]);
        }
    }
    UnrollBatch { obs, agents, agents_avail, ego_prev, ego_prev_avail, targets, future }
}

/// Number of static (map) elements: lanes then crosswalks, after the agents.
pub const STATIC_ELEMENTS: usize = LANES + CROSSWALKS;
/// First static element.
pub const FIRST_STATIC: usize = FIRST_LANE;
const _: () = assert!(POINTS >= AGENT_FRAMES && FEATURES == 3);
