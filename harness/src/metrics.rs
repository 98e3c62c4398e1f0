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
//! - comfort as nuPlan's `ego_is_comfortable` measures it: the signals filtered by
//!   Savitzky–Golay before the bounds are applied (acceleration smoothed over 7 frames, order 2;
//!   jerk, yaw rate and yaw acceleration as derivatives of a 15-frame fit, orders 2, 2 and 3; the
//!   edges fitted as scipy's `interp` mode does), then longitudinal acceleration in
//!   [−4.05, 2.40] m/s², |lateral acceleration| ≤ 4.89 m/s², |longitudinal jerk| ≤ 4.13 m/s³,
//!   |jerk| ≤ 8.37 m/s³, |yaw rate| ≤ 0.95 rad/s, |yaw acceleration| ≤ 1.93 rad/s² (the per-frame
//!   `accel_mps2`, `jerk_mps3` and `yaw_rate_radps` stay raw finite differences, as l5kit's);
//! - collisions also in nuPlan's classes ([`CollisionClass`]: stopped ego, stopped agent, active
//!   front, rear, lateral) and whether the ego was at fault by its rule (a lateral contact is the
//!   ego's fault where its box was not inside one lane of the map);
//! - off-road (nuPlan's `drivable_area_compliance`): a frame where a corner of the ego box is more
//!   than 0.3 m outside the drivable area: the map's lane surfaces, drivable-area polygons and
//!   the road side of its road edges ([`scenarios::Map::all_on_drivable_area`]);
//! - time to collision (nuPlan's `time_to_collision_within_bound`): the ego and every agent ahead
//!   of it and not already touching it projected at constant velocity in 0.1 s steps up to 3 s;
//!   the first step at which the boxes meet, `None` beyond 3 s or with the ego stopped; a frame
//!   below 0.95 s counts;
//! - progress: arc length gained along the logged path, and its ratio to the log's.

use scenarios::geometry::{wrap_angle, Path, PathProjector, SweepAxis};
use scenarios::{AgentState, OrientedBox, Scene};
use serde::{Deserialize, Serialize};

use crate::agents::{mean_log_deviation_m, AgentMode, ReactiveIdm, SimulatedAgents};
use crate::collision::{first_collision_in, CollisionClass, CollisionType, STOPPED_MPS};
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
/// Time to collision below this counts (nuPlan's `least_min_ttc`), s.
pub const TTC_BOUND_S: f64 = 0.95;
/// How far ahead time to collision looks (nuPlan's horizon), s.
pub const TTC_HORIZON_S: f64 = 3.0;
/// The step of the time-to-collision projection, s.
pub const TTC_STEP_S: f64 = 0.1;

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
    /// nuPlan's class of the contact.
    pub collision_class: Option<CollisionClass>,
    /// Whether the ego was at fault for the contact (nuPlan's rule); false without one.
    pub at_fault: bool,
    /// Time to collision at constant velocities, s; `None` beyond the 3 s horizon or stopped.
    pub ttc_s: Option<f64>,
    /// A corner of the ego box is off the drivable area (lanes, drivable areas, road edges) by
    /// more than 0.3 m.
    pub off_road: bool,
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
    /// Colliding frames where the ego was at fault (nuPlan's rule).
    pub at_fault_frames: usize,
    /// Colliding frames by nuPlan's class: stopped ego, stopped agent, active front, rear, lateral.
    pub class_frames: [usize; 5],
    /// Frames with a time to collision below 0.95 s.
    pub ttc_frames: usize,
    /// Smallest time to collision, s (the 3 s horizon where none came nearer).
    pub ttc_min_s: f64,
    /// Frames with a corner of the ego box off the drivable area.
    pub off_road_frames: usize,
    /// Mean distance of the reactive agents to their logged positions over the scene's frames,
    /// m (0 with agents replayed from the log).
    pub agents_log_deviation_m: f64,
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
    /// Every frame within nuPlan's comfort bounds, its signals filtered as nuPlan filters them.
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
    /// At-fault collision failure: at least one colliding frame where the ego was at fault.
    pub fn at_fault_fail(&self) -> bool {
        self.at_fault_frames > 0
    }
    /// Off-road failure: some frame with a corner off the drivable area.
    pub fn off_road_fail(&self) -> bool {
        self.off_road_frames > 0
    }
    /// Time-to-collision failure: some frame below 0.95 s.
    pub fn ttc_fail(&self) -> bool {
        self.ttc_frames > 0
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

/// Scores the simulated ego poses `sim` (one per frame from frame 0) against `log`, with the
/// agents as logged.
pub fn score(log: &Scene, sim: &[EgoPose]) -> (Vec<FrameMetrics>, SceneMetrics) {
    score_with(log, None, sim)
}

/// [`score`] in a closed loop of `mode`: with reactive agents they are rebuilt from the log and
/// `sim` ([`SimulatedAgents::replay`]), exactly as the run had them.
pub fn score_in(log: &Scene, mode: AgentMode, sim: &[EgoPose]) -> (Vec<FrameMetrics>, SceneMetrics) {
    match mode {
        AgentMode::Log => score(log, sim),
        AgentMode::Reactive => score_with(log, Some(&SimulatedAgents::replay(log, sim, ReactiveIdm::DEFAULT)), sim),
    }
}

/// nuPlan's tolerance of its drivable-area test, m: a corner this close to the area is on it.
pub const DRIVABLE_TOLERANCE_M: f64 = 0.3;

/// Whether every corner of `ego` lies inside one lane of `map` (its surface,
/// [`scenarios::Map::lane_surface`]): nuPlan's test of an ego that is not changing lanes and not
/// off its lanes, which decides the fault of a lateral contact.
pub fn within_one_lane(map: &scenarios::Map, ego: &OrientedBox) -> bool {
    let corners = ego.corners();
    map.nearest_lanes(ego.center, 10.0, 16).into_iter().any(|(id, _)| corners.iter().all(|c| map.on_lane(id, *c, 0.0)))
}

/// Whether a corner of `ego` is off the drivable area of `map` by more than nuPlan's tolerance
/// ([`scenarios::Map::all_on_drivable_area`]).
/// A map without lanes (a log without its map) has no drivable area to leave: never off-road.
pub fn off_road(map: &scenarios::Map, ego: &OrientedBox) -> bool {
    off_road_from(map, ego, &mut scenarios::DrivableHint::default())
}

/// [`off_road`] along a trajectory: `hint` carries the lane the ego was on and the lanes near it
/// from one frame to the next ([`scenarios::DrivableHint`]); the answer is the same.
pub fn off_road_from(map: &scenarios::Map, ego: &OrientedBox, hint: &mut scenarios::DrivableHint) -> bool {
    !map.lanes().is_empty() && !map.all_on_drivable_area_from(&ego.corners(), DRIVABLE_TOLERANCE_M, hint)
}

/// Time to collision of the ego box moving at `speed_mps` along its heading with the agents of
/// one frame, each at its own velocity (nuPlan's projection): the first step of [`TTC_STEP_S`]
/// up to [`TTC_HORIZON_S`] at which the ego meets an agent ahead of it that it does not touch
/// now. `None` where none is met, or the ego is stopped.
pub fn time_to_collision(ego: &OrientedBox, speed_mps: f64, agents: &[AgentState]) -> Option<f64> {
    if speed_mps.abs() <= STOPPED_MPS {
        return None;
    }
    let steps = (TTC_HORIZON_S / TTC_STEP_S).round() as usize;
    let velocity = scenarios::Point::from_heading(ego.yaw) * speed_mps;
    let ego_radius = ego.bounding_radius();
    let behind = crate::collision::Behind::of(ego);
    let mut best: Option<usize> = None;
    for a in agents {
        // Only what is not behind the ego counts (checked first: it is the cheapest test).
        if behind.holds(a.centroid) {
            continue;
        }
        let last = best.map_or(steps, |k| k - 1);
        let horizon = last as f64 * TTC_STEP_S;
        // The boxes can only meet while their bounding circles do: |d + w·τ| < R, a quadratic
        // in τ, so only the steps inside its roots are tested.
        let (d, w) = (a.centroid - ego.center, a.velocity_mps - velocity);
        let (l, wd) = (a.extent.length_m, a.extent.width_m);
        let qb = 2.0 * d.dot(w);
        // Apart and not closing: never met. Half the sum of the sides bounds the half-diagonal,
        // so most agents are ruled out before its square root.
        let reach_bound = ego_radius + 0.5 * (l.abs() + wd.abs());
        if qb >= 0.0 && d.norm2() >= reach_bound * reach_bound {
            continue;
        }
        let reach = ego_radius + 0.5 * (l * l + wd * wd).sqrt();
        let (qa, qc) = (w.norm2(), d.norm2() - reach * reach);
        if qc >= 0.0 && qb >= 0.0 {
            continue;
        }
        let (from, to) = if qa < 1e-12 {
            if qc >= 0.0 {
                continue;
            }
            (0.0, horizon)
        } else {
            let disc = qb * qb - 4.0 * qa * qc;
            if disc < 0.0 {
                continue;
            }
            let root = disc.sqrt();
            ((-qb - root) / (2.0 * qa), (-qb + root) / (2.0 * qa))
        };
        if to < TTC_STEP_S * 0.5 || from > horizon {
            continue;
        }
        let b = a.footprint();
        // An agent the ego touches now is a collision, not a time to one.
        if qc < 0.0 && ego.overlaps(&b) {
            continue;
        }
        let first = ((from / TTC_STEP_S).floor().max(1.0)) as usize;
        let end = ((to / TTC_STEP_S).ceil() as usize).min(last);
        let pair = scenarios::geometry::MovingPair::new(ego, &b);
        for k in first..=end {
            let tau = k as f64 * TTC_STEP_S;
            if pair.overlaps_at(ego.center + velocity * tau, b.center + a.velocity_mps * tau) {
                best = Some(k);
                break;
            }
        }
    }
    best.map(|k| k as f64 * TTC_STEP_S)
}

/// The Savitzky–Golay estimate of the `deriv`-th derivative of `y` (samples `dt` apart) at every
/// sample: a least-squares polynomial of `order` over `window` samples around it (the window
/// held inside the signal at the edges, as scipy's `interp` mode does), differentiated.
pub fn savitzky_golay(y: &[f64], window: usize, order: usize, deriv: usize, dt: f64) -> Vec<f64> {
    let n = y.len();
    let window = window.min(n);
    if window <= order || deriv > order {
        return vec![0.0; n];
    }
    // The weights that give the derivative at each position of the window: the rows of the
    // least-squares fit's pseudo-inverse, found once per position (the interior uses the middle)
    // and kept for the windows the comfort metric uses.
    let made;
    let weights: &[Vec<f64>] = match sg_kernel(window, order, deriv) {
        Some(kept) => kept,
        None => {
            made = (0..window).map(|at| savitzky_golay_weights(window, order, deriv, at)).collect::<Vec<_>>();
            &made
        }
    };
    let scale = dt.powi(deriv as i32);
    match window {
        7 => sg_apply::<7>(weights, y, scale),
        15 => sg_apply::<15>(weights, y, scale),
        _ => sg_apply_any(weights, y, window, scale),
    }
}

/// The filter's outputs: at each sample, the dot product of the window around it (held inside
/// the signal at the edges) with the weights of its position in the window, summed in window
/// order, over `scale`.
fn sg_apply_any(weights: &[Vec<f64>], y: &[f64], window: usize, scale: f64) -> Vec<f64> {
    let n = y.len();
    let half = window / 2;
    (0..n)
        .map(|i| {
            let start = i.saturating_sub(half).min(n - window);
            let w = &weights[i - start];
            w.iter().zip(&y[start..start + window]).map(|(a, b)| a * b).sum::<f64>() / scale
        })
        .collect()
}

/// [`sg_apply_any`] for a window of `W` samples known when compiling (the comfort filters' 7
/// and 15): the same sums in the same order, unrolled. The signal has at least `W` samples
/// ([`savitzky_golay`] shortens the window to the signal first).
fn sg_apply<const W: usize>(weights: &[Vec<f64>], y: &[f64], scale: f64) -> Vec<f64> {
    let n = y.len();
    let half = W / 2;
    debug_assert!(n >= W, "a signal of {n} samples for a window of {W}");
    let dot = |w: &[f64; W], ys: &[f64; W]| {
        // From −0.0, as `Sum` for f64 starts: the same bits for a sum of zeros too.
        let mut acc = -0.0;
        for k in 0..W {
            acc += w[k] * ys[k];
        }
        acc / scale
    };
    let row = |at: usize| -> &[f64; W] { weights[at].as_slice().try_into().expect("a row per window position") };
    let window = |start: usize| -> &[f64; W] { y[start..start + W].try_into().expect("the window is inside") };
    let mut out = Vec::with_capacity(n);
    // The first and last `half` samples use the edge windows, the rest the middle row.
    out.extend((0..half).map(|i| dot(row(i), window(0))));
    let middle = row(half);
    out.extend((half..n - half).map(|i| dot(middle, window(i - half))));
    out.extend((n - half..n).map(|i| dot(row(i - (n - W)), window(n - W))));
    out
}

/// The (window, order, derivative) kernels of nuPlan's comfort filters, made once.
const SG_KEPT: [(usize, usize, usize); 4] = [(7, 2, 0), (15, 2, 1), (15, 3, 2), (15, 2, 0)];

fn sg_kernel(window: usize, order: usize, deriv: usize) -> Option<&'static [Vec<f64>]> {
    static KERNELS: std::sync::OnceLock<Vec<Vec<Vec<f64>>>> = std::sync::OnceLock::new();
    let k = SG_KEPT.iter().position(|&c| c == (window, order, deriv))?;
    let all = KERNELS.get_or_init(|| {
        SG_KEPT.iter().map(|&(w, o, d)| (0..w).map(|at| savitzky_golay_weights(w, o, d, at)).collect()).collect()
    });
    Some(&all[k])
}

/// The weights of a window of `window` unit-spaced samples whose dot product with them is the
/// `deriv`-th derivative at sample `at` of their least-squares polynomial of `order`.
fn savitzky_golay_weights(window: usize, order: usize, deriv: usize, at: usize) -> Vec<f64> {
    let m = order + 1;
    let xs: Vec<f64> = (0..window).map(|j| j as f64 - at as f64).collect();
    // Normal matrix AᵀA of the Vandermonde matrix A (rows 1, x, x², …).
    let mut normal = vec![0.0; m * m];
    for x in &xs {
        for r in 0..m {
            for c in 0..m {
                normal[r * m + c] += x.powi((r + c) as i32);
            }
        }
    }
    // Row `deriv` of (AᵀA)⁻¹: solve (AᵀA) z = e_deriv (the matrix is symmetric).
    let mut e = vec![0.0; m];
    e[deriv] = 1.0;
    let z = solve(&mut normal, &mut e, m);
    let factorial: f64 = (1..=deriv).map(|k| k as f64).product();
    xs.iter().map(|x| factorial * (0..m).map(|r| z[r] * x.powi(r as i32)).sum::<f64>()).collect()
}

/// Solves the m×m system `a·x = b` by Gaussian elimination with partial pivoting.
fn solve(a: &mut [f64], b: &mut [f64], m: usize) -> Vec<f64> {
    for col in 0..m {
        let pivot = (col..m).max_by(|&r, &q| a[r * m + col].abs().total_cmp(&a[q * m + col].abs())).unwrap_or(col);
        if pivot != col {
            for c in 0..m {
                a.swap(col * m + c, pivot * m + c);
            }
            b.swap(col, pivot);
        }
        let d = a[col * m + col];
        if d == 0.0 {
            continue;
        }
        for r in col + 1..m {
            let f = a[r * m + col] / d;
            for c in col..m {
                a[r * m + c] -= f * a[col * m + c];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let tail: f64 = (r + 1..m).map(|c| a[r * m + c] * x[c]).sum();
        let d = a[r * m + r];
        x[r] = if d == 0.0 { 0.0 } else { (b[r] - tail) / d };
    }
    x
}

/// nuPlan's `ego_is_comfortable` over a trajectory of `speeds`, the accelerations between them
/// (`accels`, one per frame as `score` has them) and unwrapped `headings` (per frame, `dt`
/// apart): every filtered signal within its bound.
fn comfortable_filtered(speeds: &[f64], accels: &[f64], headings: &[f64], dt: f64) -> bool {
    let n = speeds.len();
    if n < 3 {
        return true;
    }
    // The raw accelerations between consecutive speeds (the last is 0: `speeds` repeats its
    // last value).
    let raw_accel = &accels[..n - 1];
    let yaw_rate = savitzky_golay(headings, 15, 2, 1, dt);
    let yaw_accel = savitzky_golay(headings, 15, 3, 2, dt);
    let raw_lat: Vec<f64> = (0..n - 1).map(|t| speeds[t] * yaw_rate[t]).collect();
    let lon = savitzky_golay(raw_accel, 7, 2, 0, dt);
    let lat = savitzky_golay(&raw_lat, 7, 2, 0, dt);
    let lon_jerk = savitzky_golay(&lon, 15, 2, 1, dt);
    let lat_jerk = savitzky_golay(&lat, 15, 2, 1, dt);
    let max_abs = |xs: &[f64]| xs.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let jerk_mag = lon_jerk.iter().zip(&lat_jerk).fold(0.0f64, |m, (a, b)| m.max(a.hypot(*b)));
    lon.iter().all(|a| (-4.05..=2.40).contains(a))
        && max_abs(&lat) <= 4.89
        && max_abs(&lon_jerk) <= 4.13
        && jerk_mag <= 8.37
        && max_abs(&yaw_rate) <= 0.95
        && max_abs(&yaw_accel) <= 1.93
}

/// [`score`] against the agents of a closed loop whose agents react (`agents`, simulated at
/// least as far as `sim`), or the log's where `None`.
pub fn score_with(
    log: &Scene,
    agents: Option<&SimulatedAgents<'_>>,
    sim: &[EgoPose],
) -> (Vec<FrameMetrics>, SceneMetrics) {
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
    let mut road_hint = scenarios::DrivableHint::default();
    let mut progress_hint = None;
    let mut scratch = crate::agents::FrameScratch::default();
    for t in 0..n {
        let s = simulated[t];
        let ego = log.ego_extent.at(s, sim[t].yaw_rad);
        let (rows, columns) = match agents {
            Some(a) => a.frame_in(t, &mut scratch),
            None => (log.frames[t].agents.as_slice(), log.frame_columns(t)),
        };
        let hit = first_collision_in(&ego, rows, columns);
        let class = hit.and_then(|(_, id)| rows.iter().find(|a| a.track_id == id)).map(|a| {
            let class = CollisionClass::of(&ego, v[t], &a.footprint(), a.speed_mps());
            let lateral = class == CollisionClass::ActiveLateral;
            (class, class.at_fault(!lateral || within_one_lane(&log.map, &ego)))
        });
        let d2r = (t < scored).then(|| nearest.distance(s));
        frames.push(FrameMetrics {
            frame: t,
            displacement_m: s.distance(logged[t]),
            d2r_m: d2r,
            collision: hit.map(|h| h.0),
            collision_track_id: hit.map(|h| h.1),
            collision_class: class.map(|c| c.0),
            at_fault: class.is_some_and(|c| c.1),
            ttc_s: time_to_collision(&ego, v[t], rows),
            off_road: off_road_from(&log.map, &ego, &mut road_hint),
            speed_mps: v[t],
            accel_mps2: acc[t],
            jerk_mps3: jerk[t],
            yaw_rate_radps: yaw_rate[t],
            lat_accel_mps2: v[t] * yaw_rate[t],
            progress_m: projector.project_from(s, &mut progress_hint).0,
        });
    }
    let count = |c: CollisionType| frames.iter().filter(|f| f.collision == Some(c)).count();
    let d2rs: Vec<f64> = frames.iter().filter_map(|f| f.d2r_m).collect();
    let acc_vals = &acc[..n.saturating_sub(2)];
    let jerk_vals = &jerk[..n.saturating_sub(3)];
    let yaw_vals = &yaw_rate[..n.saturating_sub(1)];
    let max_abs = |xs: &[f64]| xs.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let lat: Vec<f64> = (0..yaw_vals.len()).map(|t| v[t] * yaw_vals[t]).collect();
    let mut headings: Vec<f64> = Vec::with_capacity(n);
    for p in &sim[..n] {
        let h = match headings.last() {
            Some(&prev) => prev + wrap_angle(p.yaw_rad - prev),
            None => p.yaw_rad,
        };
        headings.push(h);
    }
    let comfortable = comfortable_filtered(&v[..n], &acc, &headings, dt);
    let delta: Vec<f64> = (0..n.saturating_sub(1)).map(|t| v[t] - v_log[t]).collect();
    let log_progress = path.length();
    let progress =
        frames.last().map(|f| f.progress_m).unwrap_or(0.0) - frames.first().map(|f| f.progress_m).unwrap_or(0.0);
    let displacements: Vec<f64> = frames.iter().skip(1).map(|f| f.displacement_m).collect();
    let class_count = |c: CollisionClass| frames.iter().filter(|f| f.collision_class == Some(c)).count();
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
        at_fault_frames: frames.iter().filter(|f| f.at_fault).count(),
        class_frames: CollisionClass::ALL.map(class_count),
        ttc_frames: frames.iter().filter(|f| f.ttc_s.is_some_and(|s| s < TTC_BOUND_S)).count(),
        ttc_min_s: frames.iter().filter_map(|f| f.ttc_s).fold(TTC_HORIZON_S, f64::min),
        off_road_frames: frames.iter().filter(|f| f.off_road).count(),
        agents_log_deviation_m: agents.and_then(|a| mean_log_deviation_m(log, a, n)).map_or(0.0, |d| d.0),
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
    use scenarios::{EgoState, Extent, Frame, Map, MapData, Point};

    use crate::kinematics::EgoPose;

    use super::*;

    #[test]
    fn nearest_point_is_the_minimum_over_every_point() {
        let mut rng = scenarios::rng::Rng::new(11);
        for _ in 0..100 {
            let n = 1 + rng.below(300);
            let pts: Vec<scenarios::Point> = (0..n)
                // Spread along y three times as far in every other case (the y sweep).
                .map(|_| {
                    let stretch = if n.is_multiple_of(2) { 3.0 } else { 1.0 };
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
        Scene::hand_built("l", 0.1, None, frames)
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
    fn the_unrolled_filters_give_the_general_ones_bits() {
        let mut rng = scenarios::rng::Rng::new(7);
        for n in [7, 8, 15, 16, 40, 248] {
            let mut y: Vec<f64> = (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect();
            y[n / 2] = -0.0;
            for &(w, o, d) in &SG_KEPT {
                if w > n {
                    continue;
                }
                let weights = sg_kernel(w, o, d).unwrap();
                let unrolled = match w {
                    7 => sg_apply::<7>(weights, &y, 0.1),
                    _ => sg_apply::<15>(weights, &y, 0.1),
                };
                let general = sg_apply_any(weights, &y, w, 0.1);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&unrolled), bits(&general), "n {n}, window {w}");
            }
        }
        // All zeros, negative ones among them: the sums' zeros keep their signs as `Sum` does.
        let zeros = [-0.0; 7];
        let kernel = sg_kernel(7, 2, 0).unwrap();
        assert_eq!(sg_apply::<7>(kernel, &zeros, 1.0)[3].to_bits(), sg_apply_any(kernel, &zeros, 7, 1.0)[3].to_bits());
    }

    #[test]
    fn savitzky_golay_is_exact_on_polynomials_of_its_order_at_the_edges_too() {
        let dt = 0.1;
        let y: Vec<f64> = (0..40)
            .map(|k| {
                let t = k as f64 * dt;
                1.0 - 2.0 * t + 0.5 * t * t * t
            })
            .collect();
        let d1 = savitzky_golay(&y, 15, 3, 1, dt);
        let d2 = savitzky_golay(&y, 15, 3, 2, dt);
        let d0 = savitzky_golay(&y, 7, 3, 0, dt);
        for (k, yk) in y.iter().enumerate() {
            let t = k as f64 * dt;
            assert!((d0[k] - yk).abs() < 1e-9, "value at {k}");
            assert!((d1[k] - (-2.0 + 1.5 * t * t)).abs() < 1e-8, "slope at {k}: {}", d1[k]);
            assert!((d2[k] - 3.0 * t).abs() < 1e-6, "curvature at {k}: {}", d2[k]);
        }
        // A step is smoothed: order 2 over 7 samples does not pass the jump through.
        let step: Vec<f64> = (0..30).map(|k| if k < 15 { 0.0 } else { 1.0 }).collect();
        let smooth = savitzky_golay(&step, 7, 2, 0, dt);
        assert!(smooth[14] > 0.05 && smooth[15] < 0.95);
    }

    fn agent_at(x: f64, vx: f64) -> AgentState {
        AgentState {
            track_id: 1,
            kind: scenarios::AgentKind::Car,
            centroid: Point::new(x, 0.0),
            yaw_rad: if vx < 0.0 { std::f64::consts::PI } else { 0.0 },
            extent: Extent { length_m: 4.5, width_m: 1.8 },
            velocity_mps: Point::new(vx, 0.0),
        }
    }

    #[test]
    fn time_to_collision_against_hand_computed_cases() {
        let ego = OrientedBox { center: Point::new(0.0, 0.0), yaw: 0.0, length: 4.87, width: 1.85 };
        // A stopped car ahead: the front (2.435 + 10τ) meets its rear (20 − 2.25) at τ = 1.53 s,
        // first seen at the 1.6 s step.
        let ttc = time_to_collision(&ego, 10.0, &[agent_at(20.0, 0.0)]).unwrap();
        assert!((ttc - 1.6).abs() < 1e-9, "{ttc}");
        // Oncoming at 10 m/s from 40 m: 35.315 m closed at 20 m/s, 1.77 s, the 1.8 s step.
        let ttc = time_to_collision(&ego, 10.0, &[agent_at(40.0, -10.0)]).unwrap();
        assert!((ttc - 1.8).abs() < 1e-9, "{ttc}");
        // The nearer of two; none beyond the 3 s horizon; none for a stopped ego or one behind.
        let two = [agent_at(40.0, -10.0), agent_at(20.0, 0.0)];
        assert!((time_to_collision(&ego, 10.0, &two).unwrap() - 1.6).abs() < 1e-9);
        assert_eq!(time_to_collision(&ego, 10.0, &[agent_at(80.0, 0.0)]), None);
        assert_eq!(time_to_collision(&ego, 0.0, &[agent_at(20.0, 0.0)]), None);
        assert_eq!(time_to_collision(&ego, 10.0, &[agent_at(-20.0, 15.0)]), None, "behind");
        // A leader pulling away is never met; one already touching is a collision, not a TTC.
        assert_eq!(time_to_collision(&ego, 10.0, &[agent_at(10.0, 12.0)]), None);
        assert_eq!(time_to_collision(&ego, 10.0, &[agent_at(4.0, 0.0)]), None);
    }

    #[test]
    fn a_frozen_ego_is_never_at_fault_and_a_moving_one_running_into_a_car_is() {
        // The L scene with a car driving along the first leg at 10 m/s from 30 m behind.
        let mut s = l_scene();
        for (k, f) in s.frames.iter_mut().enumerate() {
            f.agents = vec![agent_at(-30.0 + k as f64, 10.0)];
        }
        let frozen = vec![logged_poses(&s)[0]; 100];
        let (frames, m) = score(&s, &frozen);
        assert!(m.cl_frames() > 0, "the car drives through the frozen ego");
        assert_eq!(m.at_fault_frames, 0);
        assert_eq!(m.class_frames[0], m.cl_frames(), "all stopped-ego contacts");
        assert!(frames.iter().all(|f| !f.at_fault));
        // The ego driving east at 20 m/s into a parked car at x = 40 is at fault.
        let mut s = l_scene();
        for f in s.frames.iter_mut() {
            f.agents = vec![agent_at(40.0, 0.0)];
        }
        let sim: Vec<EgoPose> = (0..100)
            .map(|k| EgoPose { position: Point::new(2.0 * k as f64, 0.0), yaw_rad: 0.0, speed_mps: 20.0 })
            .collect();
        let (frames, m) = score(&s, &sim);
        assert!(m.at_fault_frames > 0 && m.class_frames[1] == m.at_fault_frames, "{:?}", m.class_frames);
        assert!(m.ttc_fail() && m.ttc_min_s <= TTC_BOUND_S);
        let first = frames.iter().position(|f| f.collision.is_some()).unwrap();
        assert!(frames[first - 1].ttc_s.is_some_and(|t| t <= 0.1 + 1e-9), "{:?}", frames[first - 1].ttc_s);
    }

    /// Two lanes side by side along x from 0 to 100 m, 3.5 m wide, y in [−1.75, 5.25]; the second
    /// without boundaries (1.75 m either side of its centerline).
    fn two_lane_map() -> Map {
        let lane = |id: u32, y: f64, bounds: bool| scenarios::map::Lane {
            id: scenarios::LaneId(id),
            source_id: String::new(),
            centerline: vec![Point::new(0.0, y), Point::new(100.0, y)],
            left_boundary: if bounds { vec![Point::new(0.0, y + 1.75), Point::new(100.0, y + 1.75)] } else { vec![] },
            right_boundary: if bounds { vec![Point::new(0.0, y - 1.75), Point::new(100.0, y - 1.75)] } else { vec![] },
            successors: vec![],
            predecessors: vec![],
            left_neighbours: vec![],
            right_neighbours: vec![],
            traffic_control: scenarios::map::TrafficControl::None,
            in_junction: false,
            speed_limit_mps: None,
        };
        Map::new(MapData {
            id: "two".into(),
            lanes: vec![lane(0, 0.0, true), lane(1, 3.5, false)],
            crosswalks: vec![],
            stop_lines: vec![],
            ..Default::default()
        })
    }

    #[test]
    fn off_road_inside_a_corner_out_and_fully_out() {
        let map = two_lane_map();
        let ego = |x: f64, y: f64, yaw: f64| OrientedBox { center: Point::new(x, y), yaw, length: 4.87, width: 1.85 };
        assert!(!off_road(&map, &ego(50.0, 0.0, 0.0)), "inside the first lane");
        assert!(!off_road(&map, &ego(50.0, 1.75, 0.0)), "across both lanes: still on the road");
        assert!(!off_road(&map, &ego(50.0, 3.5, 0.0)), "inside the lane without boundaries");
        // The right edge 0.2 m past the first lane's right boundary: within nuPlan's 0.3 m.
        assert!(!off_road(&map, &ego(50.0, -1.75 + 0.925 - 0.2, 0.0)));
        // 0.5 m past it: off-road; so is one corner past the end of the lanes, and all of it.
        assert!(off_road(&map, &ego(50.0, -1.75 + 0.925 - 0.5, 0.0)));
        assert!(off_road(&map, &ego(99.0, 0.0, 0.3)), "a front corner beyond x = 100");
        assert!(off_road(&map, &ego(50.0, -10.0, 0.0)), "fully out");
        // Lateral contacts: within one lane is not the ego's fault, across two it is.
        assert!(within_one_lane(&map, &ego(50.0, 0.0, 0.0)));
        assert!(!within_one_lane(&map, &ego(50.0, 1.75, 0.0)));
        // A map without lanes has no drivable area to leave.
        let empty = Map::new(MapData {
            id: "e".into(),
            lanes: vec![],
            crosswalks: vec![],
            stop_lines: vec![],
            ..Default::default()
        });
        assert!(!off_road(&empty, &ego(50.0, -10.0, 0.0)));
    }

    #[test]
    fn log_replay_is_comfortable_by_the_filtered_signals() {
        let scenes = scenarios::set::generate_range(scenarios::generated::Split::Heldout, 0, 10).unwrap();
        let uncomfortable = scenes.iter().filter(|s| !score(s, &logged_poses(s)).1.comfortable).count();
        assert!(uncomfortable <= 1, "{uncomfortable} of 10 logged scenes uncomfortable");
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
