//! Training samples from logged scenes: the observation at a frame, the logged future of the ego
//! in that frame (open-loop targets), ChauffeurNet-style perturbation, and the timelines that the
//! BPTT unroll re-expresses in each new ego frame.

use harness::kinematics::to_local;
use scenarios::rng::Rng;
use scenarios::{Point, Scene};

use crate::observation::{
    ObsInput, ObservationBatch, WorldPose, AGENTS, AGENT_FRAMES, CROSSWALKS, FEATURES, FIRST_LANE, LANES, POINTS,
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

/// Steps of the logged path ahead that the recovery of a perturbed sample steers toward.
const RECOVERY_LOOKAHEAD: usize = 5;
/// Largest heading change per step of the recovery, rad (45°/s at 10 Hz, the simulator's limit).
const RECOVERY_MAX_YAW_STEP_RAD: f64 = std::f64::consts::FRAC_PI_4 * 0.1;

/// The recovery targets of a perturbed sample: a unicycle from the perturbed pose, at the logged
/// speed of each step, steering (at most 45°/s) toward the logged path `RECOVERY_LOOKAHEAD`
/// steps ahead: kinematically consistent, and back on the logged path within the horizon for
/// the usual offsets.
fn recovery(scene: &Scene, t: usize, start: WorldPose, future: usize) -> Vec<WorldPose> {
    let last = scene.frames.len() - 1;
    let mut pose = start;
    let mut out = Vec::with_capacity(future);
    for k in 1..=future {
        let (a, b) = (WorldPose::of_log(scene, t + k - 1), WorldPose::of_log(scene, t + k));
        let step = (b.x - a.x).hypot(b.y - a.y);
        let aim = WorldPose::of_log(scene, (t + k + RECOVERY_LOOKAHEAD).min(last));
        let want = (aim.y - pose.y).atan2(aim.x - pose.x);
        let turn = scenarios::geometry::wrap_angle(want - pose.yaw_rad)
            .clamp(-RECOVERY_MAX_YAW_STEP_RAD, RECOVERY_MAX_YAW_STEP_RAD);
        // Where the ego is already at its aim (stopped), it keeps its heading.
        let turn = if step < 1e-3 { 0.0 } else { turn };
        pose.yaw_rad += turn;
        pose.x += step * pose.yaw_rad.cos();
        pose.y += step * pose.yaw_rad.sin();
        out.push(pose);
    }
    out
}

/// Moves `p` by the rigid motion that takes `from` to `to` (rotation about `from`, then the
/// translation), so that `p` keeps its pose relative to `from`.
fn carry_along(p: WorldPose, from: WorldPose, to: WorldPose) -> WorldPose {
    let dyaw = to.yaw_rad - from.yaw_rad;
    let (s, c) = dyaw.sin_cos();
    let (dx, dy) = (p.x - from.x, p.y - from.y);
    WorldPose { x: to.x + c * dx - s * dy, y: to.y + s * dx + c * dy, yaw_rad: p.yaw_rad + dyaw }
}

/// Builds the open-loop batch of `refs`. A perturbed sample moves the ego's current pose by its
/// offset (longitudinal, lateral, yaw in the ego frame) and carries the previous pose along
/// rigidly, so the ego history still shows the logged speed and heading change; its targets are
/// the [`recovery`] from there back to the logged path. l5kit fits an Ackermann trajectory by
/// bounded least squares instead and perturbs only the current frame, which leaves the speed
/// the history shows wrong by up to metres per step; here the history stays a true speed signal.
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
            let moved = offset_pose(input.ego, *off);
            input.ego_prev = input.ego_prev.map(|p| carry_along(p, input.ego, moved));
            input.ego = moved;
            input
        })
        .collect();
    let obs = ObservationBatch::build(&inputs);
    let mut targets = Vec::with_capacity(refs.len() * future * 3);
    for (r, &off) in refs.iter().zip(offsets) {
        let scene = &scenes[r.scene];
        let start = offset_pose(WorldPose::of_log(scene, r.frame), off);
        let now = start.ego_pose();
        let poses: Vec<WorldPose> = if off == (0.0, 0.0, 0.0) {
            (1..=future).map(|k| WorldPose::of_log(scene, r.frame + k)).collect()
        } else {
            recovery(scene, r.frame, start, future)
        };
        for p in poses {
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
        let now = input.ego.ego_pose();
        let chosen = input.select_agents();
        for (j, &(_, _, dense)) in chosen.iter().enumerate() {
            for k in 0..frames {
                // Timeline slot k is frame t0 − 3 + k.
                let Some(f) = (r.frame + k).checked_sub(AGENT_FRAMES - 1) else { continue };
                if f >= scene.frames.len() {
                    continue;
                }
                // The track's first row in the frame, found in the dense track column (4 bytes a
                // row) rather than among the 72-byte rows; dense tracks and ids are one to one.
                let Some(row) = scene.frame_columns(f).track.iter().position(|d| *d == dense) else { continue };
                let a = &scene.frames[f].agents[row];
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
            let p = WorldPose::of_log(scene, r.frame + k);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::FIRST_AGENT;

    fn moving_frame(scene: &Scene) -> usize {
        (1..scene.frames.len() - 30).find(|&t| scene.frames[t].ego.speed_mps > 5.0).expect("a moving frame")
    }

    #[test]
    fn unperturbed_targets_are_the_log_and_perturbed_ones_recover_to_it() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 1).unwrap();
        let s = &scenes[0];
        let t = moving_frame(s);
        let refs = [SampleRef { scene: 0, frame: t }; 3];
        let offsets = [(0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.5, -0.5, 0.4)];
        let b = open_loop_batch(&scenes, &refs, 12, &offsets);
        // Unperturbed: the logged future in the logged ego frame.
        let now = WorldPose::of_log(s, t).ego_pose();
        for k in 1..=12 {
            let p = WorldPose::of_log(s, t + k);
            let l = to_local(&now, Point::new(p.x, p.y), p.yaw_rad);
            let at = (k - 1) * 3;
            assert!((b.targets[at] as f64 - l.x).abs() < 1e-4 && (b.targets[at + 1] as f64 - l.y).abs() < 1e-4);
        }
        // Perturbed: the history moved with the ego, so it shows the same previous step.
        let prev = |i: usize| b.obs.point(i, 0, 1);
        for i in 1..3 {
            for c in 0..3 {
                assert!((prev(i)[c] - prev(0)[c]).abs() < 1e-4, "sample {i}: {:?} vs {:?}", prev(i), prev(0));
            }
        }
        // ... and the targets end closer to the logged path than they start, each step as long
        // as the logged one.
        let path: Vec<Point> = (t..=t + 12).map(|k| s.frames[k].ego.position).collect();
        for (i, off) in offsets.iter().enumerate().skip(1) {
            let start = offset_pose(WorldPose::of_log(s, t), *off).ego_pose();
            let world = |k: usize| {
                let at = (i * 12 + k) * 3;
                harness::kinematics::to_world(
                    &start,
                    harness::kinematics::LocalPose {
                        x: b.targets[at] as f64,
                        y: b.targets[at + 1] as f64,
                        yaw_rad: b.targets[at + 2] as f64,
                    },
                )
                .0
            };
            if off.2 == 0.0 {
                let d0 = scenarios::geometry::point_polyline_distance(start.position, &path);
                let d12 = scenarios::geometry::point_polyline_distance(world(11), &path);
                assert!(d12 < 0.5 * d0, "offset {off:?}: {d0} m from the path at first, {d12} m at the end");
            } else {
                // A heading offset is turned back at the simulator's 45°/s at most.
                let at = (i * 12 + 11) * 3 + 2;
                let end_yaw = start.yaw_rad + b.targets[at] as f64;
                let err = scenarios::geometry::wrap_angle(end_yaw - WorldPose::of_log(s, t + 12).yaw_rad).abs();
                assert!(err < 0.5 * off.2.abs(), "offset {off:?}: heading error {err} rad at the end");
            }
            let step = world(0).distance(start.position);
            let logged = s.frames[t + 1].ego.position.distance(s.frames[t].ego.position);
            assert!((step - logged).abs() < 1e-3, "{step} vs {logged}");
        }
        assert_eq!(b.obs.element_type(0, FIRST_AGENT), b.obs.element_type(1, FIRST_AGENT));
    }

    /// The unroll's agent timeline holds each chosen track's first row in each frame (none
    /// before the scene starts), in the frame of the ego at t0; its history slots are the
    /// observation's agent points.
    #[test]
    fn unroll_agents_are_the_chosen_tracks_first_rows() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 1).unwrap();
        let s = &scenes[0];
        let future = 12;
        let last = s.frames.len() - 1 - future;
        let refs = [moving_frame(s), 2, last].map(|frame| SampleRef { scene: 0, frame });
        let b = unroll_batch(&scenes, &refs, future);
        let frames = AGENT_FRAMES - 1 + future;
        let mut rows = 0;
        for (i, r) in refs.iter().enumerate() {
            let input = ObsInput::from_log(s, r.frame);
            let now = input.ego.ego_pose();
            let chosen = input.select_agents();
            for j in 0..AGENTS {
                for k in 0..frames {
                    let at = (i * AGENTS + j) * frames + k;
                    let row = chosen.get(j).and_then(|(id, _, _)| {
                        let f = (r.frame + k).checked_sub(AGENT_FRAMES - 1)?;
                        s.frames[f].agents.iter().find(|a| a.track_id == *id)
                    });
                    assert_eq!(b.agents_avail[at] == 1.0, row.is_some(), "sample {i}, agent {j}, slot {k}");
                    if let Some(a) = row {
                        let l = to_local(&now, a.centroid, a.yaw_rad);
                        assert_eq!(b.agents[at * 3..at * 3 + 3], [l.x as f32, l.y as f32, l.yaw_rad as f32]);
                        rows += 1;
                    }
                }
                for age in 0..AGENT_FRAMES {
                    let at = (i * AGENTS + j) * frames + AGENT_FRAMES - 1 - age;
                    assert_eq!(b.agents_avail[at] == 1.0, b.obs.available(i, FIRST_AGENT + j, age));
                }
            }
        }
        assert!(rows > 100, "the samples see agents ({rows} rows)");
    }
}
