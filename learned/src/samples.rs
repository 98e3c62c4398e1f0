//! Training samples from logged scenes: the observation at a frame, the logged future of the ego
//! in that frame (open-loop targets), ChauffeurNet-style perturbation, and the timelines that the
//! BPTT unroll re-expresses in each new ego frame.

use harness::kinematics::{to_local, LocalFrame};
use scenarios::rng::Rng;
use scenarios::{LightState, Point, Scene, TrafficControl};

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

/// The frames of `refs` that a profile with [`crate::Profile::curate_waits`] trains on: all but
/// the [`unexplained_wait`]s.
pub fn curated_refs(scenes: &[Scene], refs: Vec<SampleRef>, future: usize) -> Vec<SampleRef> {
    refs.into_iter().filter(|r| !unexplained_wait(&scenes[r.scene], r.frame, future)).collect()
}

/// Speed below which the logged ego counts as at rest, m/s.
const REST_MPS: f64 = 0.2;
/// Motion over the horizon above which a wait counts as a start, m.
const START_M: f64 = 0.3;
/// An agent whose centre is less than this far ahead of the ego's, m, and less than
/// [`BLOCKING_SIDE_M`] to either side of its heading, explains a wait.
const BLOCKING_AHEAD_M: f64 = 25.0;
/// The half-width of the stretch of [`BLOCKING_AHEAD_M`], m.
const BLOCKING_SIDE_M: f64 = 3.0;
/// How far from the lane the ego is on its centre may be, m.
const ON_LANE_M: f64 = 2.0;

/// Whether the logged ego at frame `t` waits with nothing in the way ahead of it: at rest, still
/// within [`START_M`] of where it is `future` frames later, no agent in the [`BLOCKING_AHEAD_M`] ×
/// 2·[`BLOCKING_SIDE_M`] m ahead of it, no junction movement of its route given way to
/// ([`scenarios::right_of_way::movement_blocked`] by the agents within the observation's 35 m),
/// and its lane not held by a red, yellow or unknown light (green, uncontrolled, stop or yield
/// control, or no lane found under it).
///
/// What the generated world's drivers wait for with the corridor ahead clear, measured by
/// instrumenting its traffic model (train scenes 0–199, 3,080 such frames; `docs/learned.md`):
/// a pedestrian on a crosswalk their junction movement crosses (80 %), a vehicle holding a
/// conflicting movement (18 %), a gap in priority traffic or nothing found (the rest). The
/// observation types a route movement given way to ([`crate::observation::BLOCKED_MOVEMENT_TYPE`]),
/// so those waits stay in the data with their cause in view (7,141 of the 9,381 training frames
/// that the corridor and light alone leave unexplained); the rest (2,240) say to the network
/// "at rest, the way clear: stay" with nothing to tell them from a start, and are left out.
pub fn unexplained_wait(scene: &Scene, t: usize, future: usize) -> bool {
    let Some(later) = scene.frames.get(t + future) else { return false };
    let ego = &scene.frames[t].ego;
    if ego.speed_mps >= REST_MPS || later.ego.position.distance(ego.position) > START_M {
        return false;
    }
    let frame = LocalFrame::new(ego.position, ego.yaw_rad);
    let blocked = scene.frames[t].agents.iter().any(|a| {
        let l = frame.point(a.centroid);
        l.x > 0.0 && l.x < BLOCKING_AHEAD_M && l.y.abs() < BLOCKING_SIDE_M
    });
    if blocked {
        return false;
    }
    // A movement of the route given way to (a pedestrian on its crosswalk, a vehicle on a
    // conflicting lane) explains the wait; the observation shows it.
    let given_way = scene.route().iter().any(|&id| {
        scenarios::right_of_way::movement_blocked(
            &scene.map,
            id,
            ego.position,
            ego.yaw_rad,
            &scene.frames[t].agents,
            crate::observation::RADIUS_M,
        )
    });
    if given_way {
        return false;
    }
    // A signalised lane is held unless its light is green (red, yellow, or none recorded).
    let held = ego_lane(scene, ego.position, ego.yaw_rad).is_some_and(|id| {
        scene.map.lane(id).traffic_control == TrafficControl::Signal
            && scene.frames[t].light_of(id) != Some(LightState::Green)
    });
    !held
}

/// The lane under an ego at `p` heading `yaw_rad`: the nearest lane of the scene's route within
/// [`ON_LANE_M`] of `p` whose direction there is within 45° of the heading, else the map's
/// nearest such lane.
fn ego_lane(scene: &Scene, p: Point, yaw_rad: f64) -> Option<scenarios::LaneId> {
    let map = &scene.map;
    let on_route = scene
        .route()
        .iter()
        .filter_map(|&id| scenarios::route::is_on(map, id, p, yaw_rad, ON_LANE_M).map(|at| (at.distance_m, id)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, id)| id);
    on_route.or_else(|| map.aligned_lane(p, yaw_rad, ON_LANE_M))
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
    /// Speed offset std, m/s (l5kit 0: its perturbation moves the pose only). With it, the ego
    /// history of a perturbed sample shows another speed than the log's, and its target starts
    /// at that speed and returns to the log's, so a network that sees its history cannot just
    /// repeat the speed it sees.
    #[serde(default)]
    pub speed_std_mps: f64,
    /// Chance that a perturbed sample is slowed instead of getting the speed offset: its speed
    /// (and the history's step) a fraction of the log's, uniform in [0.2, 0.9), its target the
    /// recovery back to the log's speed. A closed-loop ego that falls behind its log drives at
    /// half the log's speed for seconds, far outside what a speed offset of std 1 m/s shows the
    /// network (l5kit: none).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub slow_share: f64,
}

/// How a training sample is moved off the log: in the ego frame of its frame, and in speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Offset {
    /// Along the ego's heading, m.
    pub longitudinal_m: f64,
    /// To the ego's left, m.
    pub lateral_m: f64,
    /// Heading, rad.
    pub yaw_rad: f64,
    /// Speed, m/s (the perturbed speed is never below 0).
    pub speed_mps: f64,
    /// Factor on the log's speed before `speed_mps` is added (1: the log's; below 1 a slowed
    /// sample, [`Perturbation::slow_share`]).
    pub speed_scale: f64,
}

/// Whether a share is 0 (left out of the serialised profile, so that profiles without it keep
/// their config hash).
fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl Default for Offset {
    fn default() -> Self {
        Offset::NONE
    }
}

impl Offset {
    /// No offset: the logged sample.
    pub const NONE: Offset =
        Offset { longitudinal_m: 0.0, lateral_m: 0.0, yaw_rad: 0.0, speed_mps: 0.0, speed_scale: 1.0 };

    /// The perturbed speed for a logged one, m/s: scaled, offset, never below 0.
    pub fn speed_for(&self, logged_mps: f64) -> f64 {
        (logged_mps * self.speed_scale + self.speed_mps).max(0.0)
    }

    /// A pose offset (longitudinal m, lateral m, yaw rad) at the logged speed.
    pub fn pose(longitudinal_m: f64, lateral_m: f64, yaw_rad: f64) -> Self {
        Offset { longitudinal_m, lateral_m, yaw_rad, speed_mps: 0.0, speed_scale: 1.0 }
    }
}

impl Perturbation {
    /// The values of the paper and l5kit.
    pub const PAPER: Perturbation = Perturbation {
        lateral_std_m: 0.5,
        longitudinal_std_m: 1.5,
        yaw_std_rad: std::f64::consts::FRAC_PI_6,
        probability: 0.5,
        speed_std_mps: 0.0,
        slow_share: 0.0,
    };
    /// No perturbation.
    pub const NONE: Perturbation = Perturbation {
        lateral_std_m: 0.0,
        longitudinal_std_m: 0.0,
        yaw_std_rad: 0.0,
        probability: 0.0,
        speed_std_mps: 0.0,
        slow_share: 0.0,
    };

    /// Draws the offset of one sample: [`Offset::NONE`] but with chance `probability`.
    pub fn draw(&self, rng: &mut Rng) -> Offset {
        if self.probability <= 0.0 || !rng.chance(self.probability) {
            return Offset::NONE;
        }
        self.draw_offset(rng)
    }

    /// Draws an offset of every kind, whatever `probability` says (the off-log starts of RL
    /// episodes).
    pub fn draw_offset(&self, rng: &mut Rng) -> Offset {
        let (lon, lat, yaw) = (
            rng.normal() * self.longitudinal_std_m,
            rng.normal() * self.lateral_std_m,
            rng.normal() * self.yaw_std_rad,
        );
        let speed = if self.speed_std_mps > 0.0 { rng.normal() * self.speed_std_mps } else { 0.0 };
        if self.slow_share > 0.0 && rng.chance(self.slow_share) {
            let scale = rng.uniform(0.2, 0.9);
            return Offset { longitudinal_m: lon, lateral_m: lat, yaw_rad: yaw, speed_mps: 0.0, speed_scale: scale };
        }
        Offset { longitudinal_m: lon, lateral_m: lat, yaw_rad: yaw, speed_mps: speed, speed_scale: 1.0 }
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
fn offset_pose(p: WorldPose, o: &Offset) -> WorldPose {
    let (s, c) = p.yaw_rad.sin_cos();
    let (lon, lat) = (o.longitudinal_m, o.lateral_m);
    WorldPose { x: p.x + c * lon - s * lat, y: p.y + s * lon + c * lat, yaw_rad: p.yaw_rad + o.yaw_rad }
}

/// Least distance ahead of the ego's projection on the logged path that the recovery steers
/// toward, m.
const RECOVERY_AIM_MIN_M: f64 = 4.0;
/// Time ahead at the current speed that the recovery steers toward, s (where that is farther).
const RECOVERY_AIM_TIME_S: f64 = 0.5;
/// Largest heading change per step of the recovery, rad (45°/s at 10 Hz, the simulator's limit).
const RECOVERY_MAX_YAW_STEP_RAD: f64 = std::f64::consts::FRAC_PI_4 * 0.1;
/// Largest acceleration, m/s², that the recovery adds to the log's to close the along-track gap.
pub const RECOVERY_MAX_ACCEL_MPS2: f64 = 3.0;
/// Natural frequency of the along-track correction, rad/s (critically damped: a 1.5 m gap is
/// down to about 0.2 m after the 1.2 s horizon, as fast as 3 m/s² allows without overshoot).
const RECOVERY_OMEGA: f64 = 4.0;
/// Length of the straight extensions before and after the logged path, m: projections and aim
/// points always land on the path, even behind its start or past its end.
const RECOVERY_EXTENSION_M: f64 = 50.0;

/// The logged path of the ego from frame `t` on (frames up to `t + frames`), with straight
/// extensions at both ends, and the arc length of each logged frame on it.
fn logged_path(scene: &Scene, t: usize, frames: usize) -> (scenarios::geometry::Path, Vec<f64>) {
    let last = (t + frames).min(scene.frames.len() - 1);
    let ego = |k: usize| &scene.frames[k].ego;
    let along = |k: usize, d: f64| {
        let e = ego(k);
        Point::new(e.position.x + d * e.yaw_rad.cos(), e.position.y + d * e.yaw_rad.sin())
    };
    let mut points = vec![along(t, -RECOVERY_EXTENSION_M)];
    let mut arc = Vec::with_capacity(last - t + 1);
    let mut s = RECOVERY_EXTENSION_M;
    for k in t..=last {
        let p = ego(k).position;
        if k > t {
            s += p.distance(ego(k - 1).position);
        }
        arc.push(s);
        if points.last().is_none_or(|q| q.distance(p) > 1e-6) {
            points.push(p);
        }
    }
    points.push(along(last, RECOVERY_EXTENSION_M));
    (scenarios::geometry::Path::new(points), arc)
}

/// The recovery targets of a perturbed sample: a unicycle from the perturbed pose and speed.
/// - Along the path it tracks the log's progress: each step it drives the log's speed plus a
///   relative speed that a critically damped correction of the along-track gap (measured by
///   projection on the logged path) changes by at most [`RECOVERY_MAX_ACCEL_MPS2`]; it never
///   reverses.
/// - Across, it follows the pure-pursuit arc (at most 45°/s) toward the logged path at an arc
///   length ahead of its own projection, never less than [`RECOVERY_AIM_MIN_M`]: the aim is never
///   behind it, and the heading turns with the distance driven, so an ego queued behind a leader
///   has nothing to turn toward, and a stopped one keeps its heading.
fn recovery(scene: &Scene, t: usize, start: WorldPose, offset: &Offset, future: usize) -> Vec<WorldPose> {
    let dt = scene.dt_s;
    let (path, arc) = logged_path(scene, t, future + 20);
    let mut pose = start;
    // The ego's speed relative to the log's.
    let v0 = log_speed(scene, t);
    let mut relative_mps = (v0 * (offset.speed_scale - 1.0) + offset.speed_mps).max(-v0);
    let mut out = Vec::with_capacity(future);
    for k in 1..=future {
        let (along, _) = path.project(Point::new(pose.x, pose.y));
        let gap = along - arc[k - 1];
        let accel = (-RECOVERY_OMEGA * RECOVERY_OMEGA * gap - 2.0 * RECOVERY_OMEGA * relative_mps)
            .clamp(-RECOVERY_MAX_ACCEL_MPS2, RECOVERY_MAX_ACCEL_MPS2);
        relative_mps += accel * dt;
        let log_mps = (arc[k] - arc[k - 1]) / dt;
        let speed = (log_mps + relative_mps).max(0.0);
        relative_mps = speed - log_mps;
        let step = speed * dt;
        let aim = path.pose_at(along + (speed * RECOVERY_AIM_TIME_S).max(RECOVERY_AIM_MIN_M), 0).position;
        // Pure pursuit: the arc through the aim point has curvature 2·sin(α)/L, so the heading
        // turns in proportion to the distance driven (an ego that barely moves barely turns).
        let (dx, dy) = (aim.x - pose.x, aim.y - pose.y);
        let alpha = scenarios::geometry::wrap_angle(dy.atan2(dx) - pose.yaw_rad);
        let curvature = 2.0 * alpha.sin() / dx.hypot(dy).max(1e-6);
        let turn = (curvature * step).clamp(-RECOVERY_MAX_YAW_STEP_RAD, RECOVERY_MAX_YAW_STEP_RAD);
        pose.yaw_rad += turn;
        pose.x += step * pose.yaw_rad.cos();
        pose.y += step * pose.yaw_rad.sin();
        out.push(pose);
    }
    out
}

/// The logged ego's speed over the step into frame `t` (0 at the first frame), m/s.
fn log_speed(scene: &Scene, t: usize) -> f64 {
    if t == 0 {
        return scene.frames[0].ego.speed_mps.max(0.0);
    }
    scene.frames[t].ego.position.distance(scene.frames[t - 1].ego.position) / scene.dt_s
}

/// The previous ego pose of a perturbed sample: the logged previous pose `prev`, carried with
/// the current pose from `from` to `to` (keeping its pose relative to the current one), and its
/// distance from the current pose scaled to the perturbed speed `speed_mps` over the step `dt_s`
/// (a logged ego at rest gets a step straight behind it).
fn previous_pose(prev: WorldPose, from: WorldPose, to: WorldPose, speed_mps: f64, dt_s: f64) -> WorldPose {
    let dyaw = to.yaw_rad - from.yaw_rad;
    let (s, c) = dyaw.sin_cos();
    let (mut dx, mut dy) = (prev.x - from.x, prev.y - from.y);
    let logged = dx.hypot(dy);
    let wanted = speed_mps * dt_s;
    if logged > 1e-6 {
        (dx, dy) = (dx * wanted / logged, dy * wanted / logged);
    } else {
        (dx, dy) = (-wanted * from.yaw_rad.cos(), -wanted * from.yaw_rad.sin());
    }
    WorldPose { x: to.x + c * dx - s * dy, y: to.y + s * dx + c * dy, yaw_rad: prev.yaw_rad + dyaw }
}

/// The ego of `scene` at frame `t` moved off the log by `offset`: now (pose and speed, never
/// below 0) and one frame earlier ([`previous_pose`]; `None` at the first frame). An off-log
/// start of an RL episode, as BC-perturb's perturbed samples see it.
pub fn perturbed_ego(
    scene: &Scene,
    t: usize,
    offset: &Offset,
) -> (harness::kinematics::EgoPose, Option<harness::kinematics::EgoPose>) {
    let logged = WorldPose::of_log(scene, t);
    let moved = offset_pose(logged, offset);
    let speed_mps = offset.speed_for(scene.frames[t].ego.speed_mps);
    let step_mps = offset.speed_for(log_speed(scene, t));
    let pose = |p: WorldPose, speed_mps: f64| harness::kinematics::EgoPose {
        position: Point::new(p.x, p.y),
        yaw_rad: p.yaw_rad,
        speed_mps,
    };
    let prev = t.checked_sub(1).map(|k| {
        let p = previous_pose(WorldPose::of_log(scene, k), logged, moved, step_mps, scene.dt_s);
        pose(p, step_mps)
    });
    (pose(moved, speed_mps), prev)
}

/// Builds the open-loop batch of `refs`. A perturbed sample moves the ego's current pose by its
/// offset (longitudinal, lateral, yaw in the ego frame) and its speed by the speed offset; the
/// previous pose moves with the current one, at the distance that the perturbed speed covers in
/// a step ([`previous_pose`]), so the history shows the perturbed speed and heading change. Its
/// targets are the [`recovery`] from there back to the log. l5kit fits an Ackermann trajectory by
/// bounded least squares instead and perturbs only the current frame, which leaves the speed
/// the history shows wrong by up to metres per step.
///
/// `route`: whether the inputs show the route ([`crate::Profile::route`]).
pub fn open_loop_batch(
    scenes: &[Scene],
    refs: &[SampleRef],
    future: usize,
    offsets: &[Offset],
    route: bool,
) -> OpenLoopBatch {
    assert_eq!(refs.len(), offsets.len());
    let inputs: Vec<ObsInput<'_>> = refs
        .iter()
        .zip(offsets)
        .map(|(r, off)| {
            let scene = &scenes[r.scene];
            let mut input = ObsInput::from_log(scene, r.frame).with_route(route);
            if *off != Offset::NONE {
                let moved = offset_pose(input.ego, off);
                let step_mps = off.speed_for(log_speed(scene, r.frame));
                input.ego_prev = input.ego_prev.map(|p| previous_pose(p, input.ego, moved, step_mps, scene.dt_s));
                input.ego = moved;
                input.speed_mps = off.speed_for(input.speed_mps);
            }
            input
        })
        .collect();
    let obs = ObservationBatch::build(&inputs);
    let mut targets = Vec::with_capacity(refs.len() * future * 3);
    for (r, off) in refs.iter().zip(offsets) {
        let scene = &scenes[r.scene];
        let start = offset_pose(WorldPose::of_log(scene, r.frame), off);
        let now = start.ego_pose();
        let poses: Vec<WorldPose> = if *off == Offset::NONE {
            (1..=future).map(|k| WorldPose::of_log(scene, r.frame + k)).collect()
        } else {
            recovery(scene, r.frame, start, off, future)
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

/// Builds the unroll batch of `refs` (no perturbation: the unroll itself leaves the log), its
/// inputs with the route or without it (`route`).
pub fn unroll_batch(scenes: &[Scene], refs: &[SampleRef], future: usize, route: bool) -> UnrollBatch {
    let inputs: Vec<ObsInput<'_>> =
        refs.iter().map(|r| ObsInput::from_log(&scenes[r.scene], r.frame).with_route(route)).collect();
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

    #[test]
    fn samples_without_the_route_mark_no_lane_of_it() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 2).unwrap();
        let refs: Vec<SampleRef> = (0..2).map(|scene| SampleRef { scene, frame: 20 }).collect();
        let offsets = vec![Offset::NONE; refs.len()];
        let on_route =
            |types: &[u8]| types.iter().filter(|&&t| t as i64 >= 5 + crate::observation::ROUTE_TYPE_OFFSET).count();
        let with = open_loop_batch(&scenes, &refs, 12, &offsets, true);
        let without = open_loop_batch(&scenes, &refs, 12, &offsets, false);
        assert!(on_route(&with.obs.types) > 0, "the route is shown by default");
        assert_eq!(on_route(&without.obs.types), 0);
        assert_eq!(with.targets, without.targets, "the route changes the input, not the targets");
        assert_eq!(on_route(&unroll_batch(&scenes, &refs, 12, false).obs.types), 0);
    }

    fn moving_frame(scene: &Scene) -> usize {
        (1..scene.frames.len() - 30).find(|&t| scene.frames[t].ego.speed_mps > 5.0).expect("a moving frame")
    }

    /// The targets of sample `i` of `b` back in the world, from the perturbed start pose.
    fn world_targets(b: &OpenLoopBatch, i: usize, start: WorldPose) -> Vec<WorldPose> {
        let start = start.ego_pose();
        (0..b.future)
            .map(|k| {
                let at = (i * b.future + k) * 3;
                let local = harness::kinematics::LocalPose {
                    x: b.targets[at] as f64,
                    y: b.targets[at + 1] as f64,
                    yaw_rad: b.targets[at + 2] as f64,
                };
                let (p, yaw_rad) = harness::kinematics::to_world(&start, local);
                WorldPose { x: p.x, y: p.y, yaw_rad }
            })
            .collect()
    }

    #[test]
    fn unperturbed_targets_are_the_log_and_perturbed_ones_recover_to_it() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 1).unwrap();
        let s = &scenes[0];
        let t = moving_frame(s);
        let refs = [SampleRef { scene: 0, frame: t }; 4];
        let offsets = [
            Offset::NONE,
            Offset::pose(0.0, 1.0, 0.0),
            Offset::pose(1.5, -0.5, 0.4),
            Offset { speed_mps: -2.0, ..Offset::pose(0.0, 0.0, 0.0) },
        ];
        let b = open_loop_batch(&scenes, &refs, 12, &offsets, true);
        // Unperturbed: the logged future in the logged ego frame.
        let now = WorldPose::of_log(s, t).ego_pose();
        for k in 1..=12 {
            let p = WorldPose::of_log(s, t + k);
            let l = to_local(&now, Point::new(p.x, p.y), p.yaw_rad);
            let at = (k - 1) * 3;
            assert!((b.targets[at] as f64 - l.x).abs() < 1e-4 && (b.targets[at + 1] as f64 - l.y).abs() < 1e-4);
        }
        // The history moved with the ego: the same previous step for a pose offset, a step as
        // long as the perturbed speed covers for a speed offset.
        let prev = |i: usize| b.obs.point(i, 0, 1);
        for i in 1..3 {
            for c in 0..3 {
                assert!((prev(i)[c] - prev(0)[c]).abs() < 1e-4, "sample {i}: {:?} vs {:?}", prev(i), prev(0));
            }
        }
        let logged_step = log_speed(s, t) * s.dt_s;
        let slower = (prev(3)[0] as f64).hypot(prev(3)[1] as f64);
        assert!((slower - (logged_step - 2.0 * s.dt_s)).abs() < 1e-4, "{slower} vs {logged_step} - 0.2");
        assert!((b.obs.speed_mps[3] - (b.obs.speed_mps[0] - 2.0)).abs() < 1e-4);
        // The targets end closer to the logged path than they start.
        let path: Vec<Point> = (t..=t + 12).map(|k| s.frames[k].ego.position).collect();
        for (i, off) in offsets.iter().enumerate().skip(1).take(2) {
            let start = offset_pose(WorldPose::of_log(s, t), off);
            let poses = world_targets(&b, i, start);
            if off.yaw_rad == 0.0 {
                let d0 = scenarios::geometry::point_polyline_distance(Point::new(start.x, start.y), &path);
                let d12 = scenarios::geometry::point_polyline_distance(Point::new(poses[11].x, poses[11].y), &path);
                assert!(d12 < 0.5 * d0, "offset {off:?}: {d0} m from the path at first, {d12} m at the end");
            } else {
                // A heading offset is turned back at the simulator's 45°/s at most.
                let err =
                    scenarios::geometry::wrap_angle(poses[11].yaw_rad - WorldPose::of_log(s, t + 12).yaw_rad).abs();
                assert!(err < 0.5 * off.yaw_rad.abs(), "offset {off:?}: heading error {err} rad at the end");
            }
            let mut last = start;
            for p in &poses {
                let turn = scenarios::geometry::wrap_angle(p.yaw_rad - last.yaw_rad).abs();
                assert!(turn <= RECOVERY_MAX_YAW_STEP_RAD + 1e-6, "turn {turn}");
                last = *p;
            }
        }
        // A slower start speeds back up toward the log's speed, at most 3 m/s² beyond the log's
        // own change of speed.
        let slow = world_targets(&b, 3, WorldPose::of_log(s, t));
        let logged = |k: usize| log_speed(s, t + k);
        let mut last = (WorldPose::of_log(s, t), logged(0) - 2.0);
        for (k, p) in slow.iter().enumerate() {
            let v = (p.x - last.0.x).hypot(p.y - last.0.y) / s.dt_s;
            let log_change = logged(k + 1) - logged(k);
            let extra = (v - last.1) - log_change;
            // (The targets are f32: a micrometre of rounding is 1e-5 m/s here.)
            assert!(extra.abs() <= RECOVERY_MAX_ACCEL_MPS2 * s.dt_s + 1e-4, "step {k}: {extra} m/s beyond the log");
            last = (*p, v);
        }
        assert!(last.1 > logged(12) - 1.0, "the speed recovers: {} vs {}", last.1, logged(12));
    }

    #[test]
    fn a_slowed_sample_shows_the_slower_speed_and_its_target_speeds_back_up() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 1).unwrap();
        let s = &scenes[0];
        let t = moving_frame(s);
        let refs = [SampleRef { scene: 0, frame: t }; 2];
        let offsets = [Offset::NONE, Offset { speed_scale: 0.5, ..Offset::NONE }];
        let b = open_loop_batch(&scenes, &refs, 12, &offsets, true);
        // The history's step and the speed input are half the log's.
        let prev = b.obs.point(1, 0, 1);
        let step = (prev[0] as f64).hypot(prev[1] as f64);
        let logged_step = log_speed(s, t) * s.dt_s;
        assert!((step - 0.5 * logged_step).abs() < 1e-4, "{step} against half of {logged_step}");
        assert!((b.obs.speed_mps[1] - 0.5 * b.obs.speed_mps[0]).abs() < 1e-4);
        // The target starts at half the log's speed and gains on the log's change of speed by at
        // most 3 m/s², every step, until it is back near the log's speed.
        let targets = world_targets(&b, 1, WorldPose::of_log(s, t));
        let logged = |k: usize| log_speed(s, t + k);
        let mut last = (WorldPose::of_log(s, t), 0.5 * logged(0));
        let mut speeds = Vec::new();
        for (k, p) in targets.iter().enumerate() {
            let v = (p.x - last.0.x).hypot(p.y - last.0.y) / s.dt_s;
            let extra = (v - last.1) - (logged(k + 1) - logged(k));
            assert!(extra <= RECOVERY_MAX_ACCEL_MPS2 * s.dt_s + 1e-4, "step {k}: {extra} m/s beyond the log");
            speeds.push(v);
            last = (*p, v);
        }
        let gap = |k: usize| logged(k + 1) - speeds[k];
        assert!(gap(11) < 0.5 * gap(0), "the speed recovers: {} m/s short at first, {} at the end", gap(0), gap(11));
    }

    #[test]
    fn the_slow_share_of_perturbed_samples_is_slowed_to_a_fraction_of_the_log() {
        let p = Perturbation { probability: 1.0, speed_std_mps: 1.0, slow_share: 0.25, ..Perturbation::PAPER };
        let mut rng = Rng::new(7);
        let offsets: Vec<Offset> = (0..4000).map(|_| p.draw(&mut rng)).collect();
        let slowed: Vec<&Offset> = offsets.iter().filter(|o| o.speed_scale != 1.0).collect();
        let share = slowed.len() as f64 / offsets.len() as f64;
        assert!((share - 0.25).abs() < 0.03, "share slowed {share}");
        assert!(slowed.iter().all(|o| (0.2..0.9).contains(&o.speed_scale) && o.speed_mps == 0.0));
        assert!(offsets.iter().filter(|o| o.speed_scale == 1.0).any(|o| o.speed_mps != 0.0));
        let none = Perturbation { slow_share: 0.0, ..p };
        assert!((0..1000).all(|_| none.draw(&mut rng).speed_scale == 1.0));
    }

    /// The along-track gap to the log at each target step: the target's arc length on the
    /// logged path minus the log's own.
    fn gaps(s: &Scene, t: usize, b: &OpenLoopBatch, i: usize, start: WorldPose) -> Vec<f64> {
        let (path, arc) = logged_path(s, t, 40);
        world_targets(b, i, start)
            .iter()
            .enumerate()
            .map(|(k, p)| path.project(Point::new(p.x, p.y)).0 - arc[k + 1])
            .collect()
    }

    #[test]
    fn a_longitudinal_offset_is_closed_within_the_horizon() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 1).unwrap();
        let s = &scenes[0];
        let t = moving_frame(s);
        let offsets = [Offset::pose(-1.5, 0.0, 0.0), Offset::pose(1.5, 0.0, 0.0)];
        let b = open_loop_batch(&scenes, &[SampleRef { scene: 0, frame: t }; 2], 12, &offsets, true);
        for (i, off) in offsets.iter().enumerate() {
            let g = gaps(s, t, &b, i, offset_pose(WorldPose::of_log(s, t), off));
            assert!(g[11].abs() < 0.25, "offset {off:?}: gap {:?}", g);
            // It closes without overshoot.
            assert!(g.iter().all(|x| x * off.longitudinal_m >= -1e-6), "offset {off:?}: gap {:?}", g);
        }
    }

    #[test]
    fn a_stopped_or_creeping_ego_in_a_queue_gets_no_turn() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Train, 0, 8).unwrap();
        // Frames whose logged ego moves less than 1 m/s over the next 2 s.
        let slow: Vec<(usize, usize)> = scenes
            .iter()
            .enumerate()
            .flat_map(|(i, s)| {
                (1..s.frames.len() - 21)
                    .filter(move |&t| (t..t + 20).all(|k| log_speed(s, k + 1) < 1.0))
                    .map(move |t| (i, t))
            })
            .step_by(7)
            .take(40)
            .collect();
        assert!(slow.len() >= 10, "the scenes have queued frames ({})", slow.len());
        let stopped = slow.iter().filter(|&&(i, t)| (t..t + 13).all(|k| log_speed(&scenes[i], k + 1) < 1e-3)).count();
        assert!(stopped >= 3, "some are at rest ({stopped})");
        for off in [Offset::pose(1.5, 0.0, 0.0), Offset::pose(-1.5, 0.0, 0.0), Offset::pose(0.8, 0.0, 0.0)] {
            let refs: Vec<SampleRef> = slow.iter().map(|&(scene, frame)| SampleRef { scene, frame }).collect();
            let b = open_loop_batch(&scenes, &refs, 12, &vec![off; refs.len()], true);
            for (i, r) in refs.iter().enumerate() {
                let start = offset_pose(WorldPose::of_log(&scenes[r.scene], r.frame), &off);
                let turned: f64 = world_targets(&b, i, start)
                    .iter()
                    .scan(start.yaw_rad, |last, p| {
                        let d = scenarios::geometry::wrap_angle(p.yaw_rad - *last).abs();
                        *last = p.yaw_rad;
                        Some(d)
                    })
                    .sum();
                // No more than the log itself turns over the horizon (a queue in a curve).
                let s = &scenes[r.scene];
                let logged: f64 = (r.frame..r.frame + 12)
                    .map(|k| {
                        scenarios::geometry::wrap_angle(s.frames[k + 1].ego.yaw_rad - s.frames[k].ego.yaw_rad).abs()
                    })
                    .sum();
                assert!(
                    turned < logged + 0.02,
                    "scene {}, frame {}, offset {off:?}: turned {turned} rad, the log {logged}",
                    r.scene,
                    r.frame
                );
            }
        }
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
        let b = unroll_batch(&scenes, &refs, future, true);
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
