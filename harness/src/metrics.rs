//! Per-frame and per-scene metrics of a simulated ego trajectory against its log.
//!
//! Everything is computed from the simulated poses alone (as l5kit does), so a run, a replayed
//! log and a trajectory scored with `bench score` are measured the same way:
//! - displacement: ‖s_t − r_t‖; ADE = mean over frames 1…N−1, FDE = the last;
//! - D2R: distance to the nearest point of the whole logged ego path, for the first ⌊0.8·N⌋ frames
//!   (the other frames are not scored: `None`); a scene fails D2R when any scored frame is > 4 m;
//! - collisions: the first agent the ego box meets, typed front / rear / side ([`crate::collision`]);
//! - speed v_t = ‖s_{t+1} − s_t‖/dt, acceleration a_t = (v_{t+1} − v_t)/dt (l5kit2's
//!   `simulated_ego_acceleration`, signed here), jerk, yaw rate, lateral acceleration v·ω;
//! - passive / aggressive (l5kit): the simulated speed more than 5 m/s below / above the logged one
//!   for longer than 2.3 s without a break;
//! - comfort (nuPlan's bounds on raw finite differences, no smoothing): longitudinal acceleration
//!   in [−4.05, 2.40] m/s², |lateral acceleration| ≤ 4.89 m/s², |jerk| ≤ 4.13 m/s³, |yaw rate| ≤
//!   0.95 rad/s, |yaw acceleration| ≤ 1.93 rad/s²;
//! - progress: arc length gained along the logged path, and its ratio to the log's.

use scenarios::geometry::{wrap_angle, Path, PathProjector, SweepAxis};
use scenarios::{OrientedBox, Scene};
use serde::{Deserialize, Serialize};

use crate::collision::{first_collision_in, CollisionType};
use crate::kinematics::EgoPose;

/// Share of the frames scored by D2R.
pub const D2R_SCENE_FRACTION: f64 = 0.8;
/// D2R above this fails the scene, m.
pub const D2R_FAIL_M: f64 = 4.0;
/// |acceleration| at or above this counts as discomfort, m/s².
pub const ACC_DISCOMFORT_MPS2: f64 = 2.0;
/// Speed difference to the log that makes a passive / aggressive ego, m/s.
pub const SPEED_DELTA_MPS: f64 = 5.0;
/// How long the speed difference must last, s.
pub const SPEED_DELTA_DURATION_S: f64 = 2.3;

/// Metrics of one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameMetrics {
    /// Frame index.
    pub frame: usize,
    /// Distance to the logged ego at this frame, m.
    pub displacement_m: f64,
    /// Distance to the nearest point of the logged path, m; `None` after the scored 80%.
    pub d2r_m: Option<f64>,
    /// Contact with an agent.
    pub collision: Option<CollisionType>,
    /// Track of the agent hit.
    pub collision_track_id: Option<u64>,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Longitudinal acceleration, m/s² (0 where it cannot be computed: the last two frames).
    pub accel_mps2: f64,
    /// Longitudinal jerk, m/s³.
    pub jerk_mps3: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
    /// Lateral acceleration v·ω, m/s².
    pub lat_accel_mps2: f64,
    /// Arc length along the logged path of the nearest point, m.
    pub progress_m: f64,
}

/// Metrics of one scene.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneMetrics {
    /// Frames simulated (including the first, logged one).
    pub frames: usize,
    /// Mean displacement over frames 1…N−1, m.
    pub ade_m: f64,
    /// Displacement at the last frame, m.
    pub fde_m: f64,
    /// Mean D2R over the scored frames, m.
    pub d2r_mean_m: f64,
    /// Largest D2R over the scored frames, m.
    pub d2r_max_m: f64,
    /// Some scored frame is more than 4 m from the logged path.
    pub d2r_fail: bool,
    /// Frames with a front collision.
    pub cf_frames: usize,
    /// Frames with a rear collision.
    pub cr_frames: usize,
    /// Frames with a side collision.
    pub cs_frames: usize,
    /// Mean |acceleration| over the frames that have one, m/s².
    pub acc_abs_mean_mps2: f64,
    /// Frames with |acceleration| ≥ 2 m/s².
    pub acc_over_2_frames: usize,
    /// Frames with an acceleration value.
    pub acc_frames: usize,
    /// l5kit's passive_ego validator fails.
    pub passive: bool,
    /// l5kit's aggressive_ego validator fails.
    pub aggressive: bool,
    /// Every frame within nuPlan's comfort bounds.
    pub comfortable: bool,
    /// Largest |jerk|, m/s³.
    pub jerk_abs_max_mps3: f64,
    /// Largest |yaw rate|, rad/s.
    pub yaw_rate_abs_max_radps: f64,
    /// Largest |lateral acceleration|, m/s².
    pub lat_accel_abs_max_mps2: f64,
    /// Progress along the logged path, m.
    pub progress_m: f64,
    /// Progress relative to the log's own (1 = as far as the log).
    pub progress_ratio: f64,
}

impl SceneMetrics {
    /// Front collision failure: at least one front-colliding frame.
    pub fn cf_fail(&self) -> bool {
        self.cf_frames > 0
    }
    /// Rear collision failure.
    pub fn cr_fail(&self) -> bool {
        self.cr_frames > 0
    }
    /// Side collision failure.
    pub fn cs_fail(&self) -> bool {
        self.cs_frames > 0
    }
    /// Collision frames of any type.
    pub fn cl_frames(&self) -> usize {
        self.cf_frames + self.cr_frames + self.cs_frames
    }
    /// The paper's Failure for one scene: D2R failure plus one per collision type seen (0–4).
    pub fn failure(&self) -> usize {
        self.d2r_fail as usize + self.cf_fail() as usize + self.cr_fail() as usize + self.cs_fail() as usize
    }
}

fn longest_run_s(mask: impl Iterator<Item = bool>, dt: f64) -> f64 {
    let (mut run, mut best) = (0.0f64, 0.0f64);
    for m in mask {
        run = if m { run + dt } else { 0.0 };
        best = best.max(run);
    }
    best
}

/// Speeds from consecutive positions, m/s; the last frame repeats the one before.
fn speeds(poses: &[scenarios::Point], dt: f64) -> Vec<f64> {
    let n = poses.len();
    let mut v: Vec<f64> = poses.windows(2).map(|w| w[0].distance(w[1]) / dt).collect();
    if n >= 2 {
        v.push(v[n - 2]);
    } else {
        v.resize(n, 0.0);
    }
    v
}

/// Exact nearest-point distances to a fixed set of points (the logged path, for D2R): the points
/// sorted along their [`SweepAxis`]; a query scans outward from its own coordinate and stops on
/// each side once the gap along the axis alone is at least the best distance so far. The same
/// minimum as a scan of every point, in O(log n + k) instead of O(n) per frame.
struct NearestPoint {
    axis: SweepAxis,
    sorted: Vec<(f64, scenarios::Point)>,
}

impl NearestPoint {
    fn new(points: &[scenarios::Point]) -> Self {
        let axis = SweepAxis::of(points.iter().copied());
        let mut sorted: Vec<(f64, scenarios::Point)> = points.iter().map(|p| (axis.coord(*p), *p)).collect();
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        NearestPoint { axis, sorted }
    }

    fn distance(&self, q: scenarios::Point) -> f64 {
        let c = self.axis.coord(q);
        let at = self.sorted.partition_point(|p| p.0 < c);
        let mut best = f64::INFINITY;
        for (k, p) in &self.sorted[at..] {
            if k - c >= best {
                break;
            }
            best = best.min(p.distance(q));
        }
        for (k, p) in self.sorted[..at].iter().rev() {
            if c - k >= best {
                break;
            }
            best = best.min(p.distance(q));
        }
        best
    }
}

/// Scores the simulated ego poses `sim` (one per frame from frame 0) against `log`.
pub fn score(log: &Scene, sim: &[EgoPose]) -> (Vec<FrameMetrics>, SceneMetrics) {
    let n = sim.len().min(log.frames.len());
    let dt = log.dt_s;
    let logged: Vec<scenarios::Point> = log.frames[..n].iter().map(|f| f.ego.position).collect();
    let path = Path::new(if logged.len() >= 2 { logged.clone() } else { vec![logged[0], logged[0]] });
    let simulated: Vec<scenarios::Point> = sim[..n].iter().map(|p| p.position).collect();
    let scored = (n as f64 * D2R_SCENE_FRACTION).floor() as usize;
    let v = speeds(&simulated, dt);
    let v_log = speeds(&logged, dt);
    let acc: Vec<f64> = (0..n).map(|t| if t + 2 < n { (v[t + 1] - v[t]) / dt } else { 0.0 }).collect();
    let jerk: Vec<f64> = (0..n).map(|t| if t + 3 < n { (acc[t + 1] - acc[t]) / dt } else { 0.0 }).collect();
    let yaw_rate: Vec<f64> =
        (0..n).map(|t| if t + 1 < n { wrap_angle(sim[t + 1].yaw_rad - sim[t].yaw_rad) / dt } else { 0.0 }).collect();
    let nearest = NearestPoint::new(&logged);
    let projector = PathProjector::new(&path);
    let mut frames = Vec::with_capacity(n);
    for t in 0..n {
        let s = simulated[t];
        let ego = OrientedBox {
            center: s,
            yaw: sim[t].yaw_rad,
            length: log.ego_extent.length_m,
            width: log.ego_extent.width_m,
        };
        let hit = first_collision_in(&ego, &log.frames[t].agents, log.frame_columns(t));
        let d2r = (t < scored).then(|| nearest.distance(s));
        frames.push(FrameMetrics {
            frame: t,
            displacement_m: s.distance(logged[t]),
            d2r_m: d2r,
            collision: hit.map(|h| h.0),
            collision_track_id: hit.map(|h| h.1),
            speed_mps: v[t],
            accel_mps2: acc[t],
            jerk_mps3: jerk[t],
            yaw_rate_radps: yaw_rate[t],
            lat_accel_mps2: v[t] * yaw_rate[t],
            progress_m: projector.project(s).0,
        });
    }
    let count = |c: CollisionType| frames.iter().filter(|f| f.collision == Some(c)).count();
    let d2rs: Vec<f64> = frames.iter().filter_map(|f| f.d2r_m).collect();
    let acc_vals = &acc[..n.saturating_sub(2)];
    let jerk_vals = &jerk[..n.saturating_sub(3)];
    let yaw_vals = &yaw_rate[..n.saturating_sub(1)];
    let yaw_acc: Vec<f64> = yaw_vals.windows(2).map(|w| (w[1] - w[0]) / dt).collect();
    let max_abs = |xs: &[f64]| xs.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let lat: Vec<f64> = (0..yaw_vals.len()).map(|t| v[t] * yaw_vals[t]).collect();
    let comfortable = acc_vals.iter().all(|a| (-4.05..=2.40).contains(a))
        && max_abs(&lat) <= 4.89
        && max_abs(jerk_vals) <= 4.13
        && max_abs(yaw_vals) <= 0.95
        && max_abs(&yaw_acc) <= 1.93;
    let delta: Vec<f64> = (0..n.saturating_sub(1)).map(|t| v[t] - v_log[t]).collect();
    let log_progress = path.length();
    let progress =
        frames.last().map(|f| f.progress_m).unwrap_or(0.0) - frames.first().map(|f| f.progress_m).unwrap_or(0.0);
    let displacements: Vec<f64> = frames.iter().skip(1).map(|f| f.displacement_m).collect();
    let metrics = SceneMetrics {
        frames: n,
        ade_m: if displacements.is_empty() {
            0.0
        } else {
            displacements.iter().sum::<f64>() / displacements.len() as f64
        },
        fde_m: frames.last().map(|f| f.displacement_m).unwrap_or(0.0),
        d2r_mean_m: if d2rs.is_empty() { 0.0 } else { d2rs.iter().sum::<f64>() / d2rs.len() as f64 },
        d2r_max_m: d2rs.iter().copied().fold(0.0, f64::max),
        d2r_fail: d2rs.iter().any(|d| *d > D2R_FAIL_M),
        cf_frames: count(CollisionType::Front),
        cr_frames: count(CollisionType::Rear),
        cs_frames: count(CollisionType::Side),
        acc_abs_mean_mps2: if acc_vals.is_empty() {
            0.0
        } else {
            acc_vals.iter().map(|a| a.abs()).sum::<f64>() / acc_vals.len() as f64
        },
        acc_over_2_frames: acc_vals.iter().filter(|a| a.abs() >= ACC_DISCOMFORT_MPS2).count(),
        acc_frames: acc_vals.len(),
        passive: longest_run_s(delta.iter().map(|d| *d < -SPEED_DELTA_MPS), dt) > SPEED_DELTA_DURATION_S,
        aggressive: longest_run_s(delta.iter().map(|d| *d > SPEED_DELTA_MPS), dt) > SPEED_DELTA_DURATION_S,
        comfortable,
        jerk_abs_max_mps3: max_abs(jerk_vals),
        yaw_rate_abs_max_radps: max_abs(yaw_vals),
        lat_accel_abs_max_mps2: max_abs(&lat),
        progress_m: progress,
        progress_ratio: if log_progress > 0.0 { progress / log_progress } else { 1.0 },
    };
    (frames, metrics)
}

/// The logged ego of `scene` as simulated poses (what log replay produces).
pub fn logged_poses(scene: &Scene) -> Vec<EgoPose> {
    scene.frames.iter().map(|f| EgoPose::from(&f.ego)).collect()
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use scenarios::{EgoState, Extent, Frame, Map, MapData, Point, SceneOrigin};

    use super::*;

    #[test]
    fn nearest_point_is_the_minimum_over_every_point() {
        let mut rng = scenarios::rng::Rng::new(11);
        for _ in 0..100 {
            let n = 1 + rng.below(300);
            let pts: Vec<scenarios::Point> = (0..n)
                // Spread along y three times as far in every other case (the y sweep).
                .map(|_| {
                    let stretch = if n % 2 == 0 { 3.0 } else { 1.0 };
                    scenarios::Point::new(rng.uniform(-50.0, 50.0).round(), stretch * rng.uniform(-50.0, 50.0))
                })
                .collect();
            let index = NearestPoint::new(&pts);
            for _ in 0..20 {
                let q = scenarios::Point::new(rng.uniform(-80.0, 80.0), rng.uniform(-80.0, 80.0));
                let brute = pts.iter().map(|r| r.distance(q)).fold(f64::INFINITY, f64::min);
                assert_eq!(index.distance(q), brute);
            }
        }
    }

    /// An L-shaped logged path: 50 frames east at 10 m/s, then 50 north.
    fn l_scene() -> Scene {
        let frames = (0..100)
            .map(|k| {
                let p = if k < 50 { Point::new(k as f64, 0.0) } else { Point::new(49.0, (k - 49) as f64) };
                Frame {
                    timestamp_s: k as f64 * 0.1,
                    ego: EgoState {
                        position: p,
                        yaw_rad: if k < 50 { 0.0 } else { std::f64::consts::FRAC_PI_2 },
                        speed_mps: 10.0,
                    },
                    agents: vec![],
                    traffic_lights: vec![],
                }
            })
            .collect();
        Scene {
            id: "l".into(),
            origin: SceneOrigin::Log { dataset: "test".into(), file: String::new() },
            dt_s: 0.1,
            ego_extent: Extent::L5KIT_EGO,
            ego_track_id: None,
            map: Arc::new(Map::new(MapData { id: "m".into(), lanes: vec![], crosswalks: vec![], stop_lines: vec![] })),
            frames,
            columns: Default::default(),
            route: Default::default(),
        }
    }

    #[test]
    fn replaying_the_log_scores_zero() {
        let s = l_scene();
        let (frames, m) = score(&s, &logged_poses(&s));
        assert_eq!(m.ade_m, 0.0);
        assert_eq!(m.d2r_max_m, 0.0);
        assert_eq!(m.failure(), 0);
        assert_eq!(frames.iter().filter(|f| f.d2r_m.is_some()).count(), 80);
        assert!((m.progress_ratio - 1.0).abs() < 1e-9);
        assert!(!m.passive && !m.aggressive);
    }

    #[test]
    fn d2r_is_the_distance_to_the_nearest_logged_point() {
        let s = l_scene();
        let mut sim = logged_poses(&s);
        // Frame 10 moved 3 m north: nearest logged point is (10, 0), 3 m away, while frame 60 at
        // (49, 11) moved 5 m east gives (54, 11): nearest logged point (49, 11), 5 m.
        sim[10].position = Point::new(10.0, 3.0);
        sim[60].position = Point::new(54.0, 11.0);
        // Frame 90 is not scored (only the first 80 are).
        sim[90].position = Point::new(100.0, 100.0);
        let (frames, m) = score(&s, &sim);
        assert!((frames[10].d2r_m.unwrap() - 3.0).abs() < 1e-12);
        assert!((frames[60].d2r_m.unwrap() - 5.0).abs() < 1e-12);
        assert_eq!(frames[90].d2r_m, None);
        assert!(m.d2r_fail && (m.d2r_max_m - 5.0).abs() < 1e-12);
        assert!((frames[10].displacement_m - 3.0).abs() < 1e-12);
        // A point off the corner: nearest logged point is the corner (49, 0) or (49, 1).
        sim[20].position = Point::new(52.0, -4.0);
        let (frames, _) = score(&s, &sim);
        assert!((frames[20].d2r_m.unwrap() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn a_frozen_ego_is_passive_and_makes_no_progress() {
        let s = l_scene();
        let sim = vec![logged_poses(&s)[0]; 100];
        let (_, m) = score(&s, &sim);
        assert!(m.passive && !m.aggressive);
        assert!(m.progress_ratio.abs() < 1e-9);
        assert!(!m.d2r_fail && m.d2r_max_m == 0.0, "D2R measures to the whole logged path, which starts here");
        assert!(m.ade_m > 10.0);
        assert!((m.acc_abs_mean_mps2).abs() < 1e-12 && m.comfortable);
    }
}
