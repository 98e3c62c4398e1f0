//! The other agents in closed loop: replayed from the log, or reactive.
//!
//! - [`AgentMode::Log`] (the default, l5kit's and the paper's setting): every agent is where the
//!   log has it, whatever the ego does.
//! - [`AgentMode::Reactive`] (nuPlan's reactive-agents challenge, Waymax's IDM agents): vehicles
//!   that move in the log (cars, buses, trucks, cyclists, and `other` tracks) keep their logged
//!   path and want their logged speed, and a longitudinal IDM along that path slows them for
//!   whatever is ahead of them on it within a corridor of their width: the simulated ego (at any
//!   heading) or another agent going their way. They neither leave their path nor overtake, and
//!   close a gap to their log at a bounded speed once the way is clear. Pedestrians and vehicles
//!   that never move are replayed. Every agent appears and leaves when the log says.
//!
//! A reactive agent that nothing slows is exactly its log (the logged row, to the bit). The
//! agents of frame t+1 are a function of frame t and the ego at t only (the same lockstep as
//! the ego's), so [`SimulatedAgents::replay`] rebuilds them from a scene and the simulated ego
//! poses alone: the metrics and the playback of a run need nothing stored beyond the ego.

use scenarios::columns::FrameColumns;
use scenarios::geometry::{box_union, Point};
use scenarios::tracks::{Coarse, LoggedPath, RunBoxes};
use scenarios::{AgentState, OrientedBox, Scene};
use serde::{Deserialize, Serialize};

use crate::kinematics::EgoPose;

/// Which agents a closed loop has: replayed or reactive.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentMode {
    /// Every agent replays its log.
    #[default]
    Log,
    /// Moving vehicles follow their logged path with an IDM that reacts to what is ahead.
    Reactive,
}

impl AgentMode {
    /// Lower-case name, as on the command line and in manifests.
    pub fn name(self) -> &'static str {
        match self {
            AgentMode::Log => "log",
            AgentMode::Reactive => "reactive",
        }
    }

    /// The mode called `name` (`log` or `reactive`).
    pub fn parse(name: &str) -> Option<AgentMode> {
        match name {
            "log" => Some(AgentMode::Log),
            "reactive" => Some(AgentMode::Reactive),
            _ => None,
        }
    }
}

/// The reactive agents' longitudinal model (IDM, Treiber et al. 2000) and its bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReactiveIdm {
    /// Maximum acceleration a of the IDM, m/s².
    pub accel_mps2: f64,
    /// Comfortable deceleration b of the IDM, m/s².
    pub comfortable_brake_mps2: f64,
    /// Hardest braking, m/s².
    pub max_brake_mps2: f64,
    /// Standstill gap s0, m.
    pub min_gap_m: f64,
    /// Time headway T, s.
    pub headway_s: f64,
    /// Lag behind the log closed per second once the way is clear, at most this much above the
    /// logged speed, m/s.
    pub catch_up_mps: f64,
    /// Time constant of closing the lag, s.
    pub catch_up_s: f64,
    /// Farthest ahead an obstacle is looked for, m.
    pub lookahead_max_m: f64,
    /// Another agent counts as ahead when it heads within this angle of the path, rad (the ego
    /// counts at any heading).
    pub same_way_rad: f64,
    /// The ego counts also where it will be this much later at its velocity, s.
    pub anticipation_s: f64,
}

impl ReactiveIdm {
    /// The model of `--agents reactive`: a headway of 0.8 s and 1.5 m at standstill, short
    /// enough that the log's own following distances rarely make an agent brake, with the IDM's
    /// approach term for a slower or stopped obstacle.
    pub const DEFAULT: ReactiveIdm = ReactiveIdm {
        accel_mps2: 2.0,
        comfortable_brake_mps2: 3.0,
        max_brake_mps2: 8.0,
        min_gap_m: 1.5,
        headway_s: 0.8,
        catch_up_mps: 3.0,
        catch_up_s: 2.0,
        lookahead_max_m: 60.0,
        same_way_rad: std::f64::consts::FRAC_PI_3,
        anticipation_s: 1.0,
    };

    /// The IDM's acceleration without its free-road term, for a gap `gap_m` to an obstacle
    /// moving at `lead_mps` along the path (at most `accel_mps2`, at least the hardest braking).
    pub fn interaction_mps2(&self, v_mps: f64, lead_mps: f64, gap_m: f64) -> f64 {
        let dynamic = v_mps * self.headway_s
            + v_mps * (v_mps - lead_mps) / (2.0 * (self.accel_mps2 * self.comfortable_brake_mps2).sqrt());
        let desired = self.min_gap_m + dynamic.max(0.0);
        let gap = gap_m.max(0.01);
        (self.accel_mps2 * (1.0 - (desired / gap).powi(2))).max(-self.max_brake_mps2)
    }

    /// How far ahead to look at speed `v_mps`: the desired gap at full approach plus a margin.
    fn lookahead_m(&self, v_mps: f64) -> f64 {
        let stop = v_mps * v_mps / (2.0 * self.comfortable_brake_mps2);
        (self.min_gap_m + v_mps * self.headway_s + 2.0 * stop + 10.0).min(self.lookahead_max_m)
    }
}

/// A lagging agent drives at least this much faster than its log until it is back on it, m/s.
const MIN_CATCH_UP_MPS: f64 = 0.5;

/// One reactive track: its logged path (the scene's, [`scenarios::tracks::LoggedPath`]) and its
/// simulated state along it.
#[derive(Clone, Debug)]
struct Track<'s> {
    /// What a step reads of its logged path, held here: the tracks of a scene lie side by side,
    /// so a step finds where the path's arrays are without first loading the path (cold by then).
    log: LogView<'s>,
    /// Simulated arc length and speed along the path (set through [`Track::move_to`]).
    s_m: f64,
    v_mps: f64,
    /// Where the agent is on the log to the bit (so it is given the logged row).
    on_log: bool,
    /// The end of the last stretch ahead ([`Track::window`]), where the next one's end is looked
    /// for first: it moves by a chord or two from frame to frame.
    window_end: usize,
    /// Where `s_m` lies on the path, kept with it: `s_m` never decreases, so each is found by
    /// scanning on from the last instead of searching the whole path every frame.
    at: PathIndex,
    /// On its log, but `s_m`, `v_mps` and `at` not brought up to the current frame: the frames
    /// it was clear of everything ([`Track::clear_of`]) were skipped ([`Track::sync`]).
    stale: bool,
}

/// What a step reads of a [`LoggedPath`]: its arrays, first frame, track and half-sides.
#[derive(Clone, Copy, Debug)]
struct LogView<'s> {
    track_id: u64,
    /// Beyond this distance (plus the other's radius) from the track nothing is in reach of
    /// [`obstacle_ahead`]'s first test at any speed: its longest look-ahead, half the track's
    /// length and width, [`CORRIDOR_MARGIN_M`], and 1 cm more.
    clear_reach_m: f64,
    half_length_m: f64,
    half_width_m: f64,
    first: usize,
    arc: &'s [f64],
    points: &'s [Point],
    yaws: &'s [f64],
    rows: &'s [Option<u32>],
    coarse: &'s [Coarse],
    coarse_boxes: &'s RunBoxes,
}

/// How far beyond its reach and its own front a track's corridor search looks: enough for the
/// largest box (a bus's half-diagonal).
const CORRIDOR_MARGIN_M: f64 = 10.0;

impl<'s> LogView<'s> {
    fn of(path: &'s LoggedPath, idm: &ReactiveIdm) -> Self {
        LogView {
            track_id: path.track_id,
            clear_reach_m: idm.lookahead_max_m
                + 0.5 * path.extent.length_m
                + CORRIDOR_MARGIN_M
                + 0.5 * path.extent.width_m
                + 0.01,
            half_length_m: 0.5 * path.extent.length_m,
            half_width_m: 0.5 * path.extent.width_m,
            first: path.first,
            arc: &path.arc,
            points: &path.points,
            yaws: &path.yaws,
            rows: &path.rows,
            coarse: &path.coarse,
            coarse_boxes: &path.coarse_boxes,
        }
    }
}

/// Where an arc length lies on a track's path: the last frame whose logged arc length is at
/// most it (0 where none is), and the number of coarse chords that end at or before it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct PathIndex {
    point: usize,
    coarse_done: usize,
}

impl PathIndex {
    /// The index of arc length `s` on `path`, scanning on from `self`, an index of an arc
    /// length at most `s` (or the start).
    fn advanced(self, path: &LogView<'_>, s: f64) -> PathIndex {
        let PathIndex { mut point, mut coarse_done } = self;
        while point + 1 < path.arc.len() && path.arc[point + 1] <= s {
            point += 1;
        }
        while coarse_done < path.coarse.len() && path.coarse[coarse_done].arc1 <= s {
            coarse_done += 1;
        }
        let found = PathIndex { point, coarse_done };
        debug_assert_eq!(found, PathIndex::searched(path, s), "the scan finds what a search finds");
        found
    }

    /// The index of arc length `s` on `path`, by binary search.
    fn searched(path: &LogView<'_>, s: f64) -> PathIndex {
        PathIndex {
            point: path.arc.partition_point(|a| *a <= s).saturating_sub(1),
            coarse_done: path.coarse.partition_point(|c| c.arc1 <= s),
        }
    }
}

impl Track<'_> {
    fn last(&self) -> usize {
        self.log.first + self.log.points.len() - 1
    }

    /// Whether the log has the track (or a gap of it) at frame `t`.
    fn spans(&self, t: usize) -> bool {
        (self.log.first..=self.last()).contains(&t)
    }

    /// Brings a stale track ([`Track::stale`]) up to frame `t`: on its log, at the log's arc
    /// length and speed, as stepping it on its log frame by frame would have left it.
    fn sync(&mut self, t: usize, dt: f64) {
        if self.stale {
            self.move_to(self.log_arc(t));
            self.v_mps = self.log_speed(t, dt).max(0.0);
            self.stale = false;
        }
    }

    /// Whether the track, on its log at frame `t`, is beyond reach of everything an agent on its
    /// log reacts to (the ego now and a moment ahead, the agents off their log): the test that
    /// [`obstacle_ahead`] starts with, taken at the longest look-ahead and from the logged point
    /// (the track's position to rounding), with a centimetre to spare. Where it holds, that test
    /// would hold too, and the step would leave the track on its log: nothing of its path but
    /// that point is read.
    fn clear_of(&self, t: usize, around: &Around<'_>) -> bool {
        let p = self.log.points[t - self.log.first];
        let apart = |c: Point, r: f64| (c - p).norm2() > (self.log.clear_reach_m + r).powi(2);
        let columns = around.columns;
        apart(around.ego.center, around.ego.radius)
            && apart(around.ego_ahead.center, around.ego.radius)
            && around.off_log_rows.iter().all(|&r| {
                let r = r as usize;
                apart(Point::new(columns.x[r], columns.y[r]), columns.half_sides[r])
            })
    }

    /// Puts the agent on its log at frame `t`, at the log's speed onward.
    fn start_at(&mut self, t: usize, dt: f64) {
        self.move_to(self.log_arc(t));
        self.v_mps = self.log_speed(t, dt);
        self.on_log = true;
    }

    /// Moves the agent to arc length `s` along its path.
    fn move_to(&mut self, s: f64) {
        self.at = if s >= self.s_m { self.at.advanced(&self.log, s) } else { PathIndex::searched(&self.log, s) };
        self.s_m = s;
    }

    /// Arc length of the log at frame `t` (clamped to the track's frames).
    fn log_arc(&self, t: usize) -> f64 {
        self.log.arc[t.saturating_sub(self.log.first).min(self.log.arc.len() - 1)]
    }

    /// The logged path's speed from frame `t` to `t + 1`, m/s.
    fn log_speed(&self, t: usize, dt: f64) -> f64 {
        (self.log_arc(t + 1) - self.log_arc(t)) / dt
    }

    /// The segment holding the agent: the last frame `k` whose logged arc length is at most
    /// `s_m`, and a segment of positive length after it where there is one.
    fn segment(&self) -> usize {
        let n = self.log.arc.len();
        if n < 2 {
            return 0;
        }
        let mut k = self.at.point.min(n - 2);
        // Skip forward over standstill segments to the one that moves on from here.
        while k + 2 < n && self.log.arc[k + 1] - self.log.arc[k] <= 0.0 {
            k += 1;
        }
        k
    }

    /// The agent's position, the frame `k` whose segment holds it, and whether that segment
    /// has length (else the path stands still there, or has one point).
    fn locate(&self) -> (Point, usize, bool) {
        if self.log.points.len() < 2 {
            return (self.log.points[0], 0, false);
        }
        let k = self.segment();
        let (a, b) = (self.log.points[k], self.log.points[k + 1]);
        let len = self.log.arc[k + 1] - self.log.arc[k];
        if len <= 1e-6 {
            return (a, k, false);
        }
        let t = ((self.s_m - self.log.arc[k]) / len).clamp(0.0, 1.0);
        (a + (b - a) * t, k, true)
    }

    /// The agent's position (that of [`Track::pose`], without its heading).
    fn position(&self) -> Point {
        self.locate().0
    }

    /// The agent's position and heading: its segment's heading, or the logged yaw where the
    /// path stands still.
    fn pose(&self) -> (Point, f64) {
        let (position, k, moving) = self.locate();
        let yaw = if moving { (self.log.points[k + 1] - self.log.points[k]).heading() } else { self.log.yaws[k] };
        (position, yaw)
    }

    /// The stretch of path from the agent (at `origin`) to arc length `to_m`: its coarse
    /// segments, the path's direction at its start, and the box of its points.
    fn window(&mut self, to_m: f64, origin: Point) -> Window {
        let from_m = self.s_m;
        let coarse = &self.log.coarse;
        let first = self.at.coarse_done.min(coarse.len().saturating_sub(1));
        // The chords from `first` that start by `to_m` (their starts' arc lengths increase), from
        // where the last stretch ended.
        let mut end = self.window_end.clamp(first, coarse.len());
        while end < coarse.len() && coarse[end].arc0 <= to_m {
            end += 1;
        }
        while end > first && coarse[end - 1].arc0 > to_m {
            end -= 1;
        }
        debug_assert_eq!(end, first + coarse[first..].partition_point(|c| c.arc0 <= to_m));
        self.window_end = end;
        let at = [origin.x, origin.y, origin.x, origin.y];
        let bounds = self.log.coarse_boxes.of(first..end).map_or(at, |run| box_union(&[at, run]));
        debug_assert_eq!(
            bounds,
            coarse[first..end].iter().fold(at, |u, c| box_union(&[u, c.bounds])),
            "the table's box is the scan's"
        );
        Window { first, end, from_m, to_m, dir: coarse[first].dir, bounds }
    }

    /// Where each of `points` lies along the window: its distance along the path beyond the
    /// window's start and its signed lateral offset, for the segment it is nearest to laterally
    /// among those whose span holds its foot; `None` for a point beside no segment.
    fn along<const N: usize>(&self, w: &Window, points: &[Point; N]) -> [Option<(f64, f64)>; N] {
        let mut best: [Option<(f64, f64)>; N] = [None; N];
        for k in w.first..w.end {
            let c = &self.log.coarse[k];
            let (first_segment, last_segment) = (k == w.first, k + 1 == self.log.coarse.len());
            for (p, best) in points.iter().zip(best.iter_mut()) {
                let rel = *p - c.start;
                let along = rel.dot(c.dir);
                let s = c.arc0 + along * c.arc_per_m;
                let inside = (along >= 0.0 || first_segment) && (along <= c.chord || last_segment);
                if inside && s > w.from_m && s <= w.to_m {
                    let lateral = c.dir.cross(rel);
                    if best.is_none_or(|(_, l)| lateral.abs() < l.abs()) {
                        *best = Some((s - w.from_m, lateral));
                    }
                }
            }
        }
        best
    }
}

/// A stretch of a track's path ahead of it ([`Track::window`]).
struct Window {
    /// Coarse segments `first..end`.
    first: usize,
    end: usize,
    from_m: f64,
    to_m: f64,
    /// The path's unit direction at the start.
    dir: Point,
    /// The box of the window's points, `[min x, min y, max x, max y]`.
    bounds: [f64; 4],
}

impl Window {
    /// Whether a disc at `p` of radius `r` can reach the box of the window's points (so the
    /// corridor, where `r` includes its half-width).
    fn may_reach(&self, p: Point, r: f64) -> bool {
        let [x0, y0, x1, y1] = self.bounds;
        p.x >= x0 - r && p.x <= x1 + r && p.y >= y0 - r && p.y <= y1 + r
    }
}

/// The agents of every frame of one scene's closed loop: frames up to the last simulated one are
/// simulated, the others are still the log's (and never shown).
///
/// Of the frames where some row left its log only the rows that moved are stored (row, position,
/// heading and speed, one frame after the other in one store); every other row, and every row of
/// every other frame, is the scene's own, borrowed: a closed loop over a whole set holds one world
/// per scene at once, and most rows of most frames are the log. A changed frame's full rows are
/// built where they are read: once, and kept, for [`SimulatedAgents::frame`] (a planner's view);
/// in a caller's scratch for [`SimulatedAgents::frame_in`] (the metrics, which read every frame
/// once).
#[derive(Clone, Debug)]
pub struct SimulatedAgents<'s> {
    scene: &'s Scene,
    /// The simulated frames that differ from the log.
    changed: ChangedFrames,
    tracks: Vec<Track<'s>>,
    /// The last simulated frame.
    now: usize,
    dt: f64,
    idm: ReactiveIdm,
    /// Scratch: the rows of the current frame that are off their log.
    off_log: Vec<u32>,
    /// Scratch: the centroid columns of the current frame where it changed.
    current_x: Vec<f64>,
    current_y: Vec<f64>,
    /// Scratch: per row of the current frame, its entry in the frame's moved rows (or `NOT_MOVED`).
    moved_at: Vec<u32>,
    /// Scratch: the rows of the next frame that left their log.
    next_moved: Vec<Moved>,
}

/// A row that left its log in a simulated frame: its new centroid, heading and speed.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Moved {
    row: u32,
    position: Point,
    yaw_rad: f64,
    v_mps: f64,
}

impl Moved {
    /// The logged row `logged` moved here.
    fn apply(&self, logged: &AgentState) -> AgentState {
        AgentState {
            centroid: self.position,
            yaw_rad: self.yaw_rad,
            velocity_mps: Point::from_heading(self.yaw_rad) * self.v_mps,
            ..*logged
        }
    }
}

/// `moved_at` of a row that is where the log has it.
const NOT_MOVED: u32 = u32::MAX;

/// A changed frame's rows and centroid columns in full: the log's, with the moved rows applied.
#[derive(Clone, Debug, Default)]
pub struct FrameScratch {
    rows: Vec<AgentState>,
    x: Vec<f64>,
    y: Vec<f64>,
}

impl FrameScratch {
    /// Frame `t` of `scene` with `moved` applied, built here (its old content dropped).
    fn build(&mut self, scene: &Scene, t: usize, moved: &[Moved]) {
        self.rows.clear();
        self.rows.extend_from_slice(&scene.frames[t].agents);
        for m in moved {
            let r = m.row as usize;
            self.rows[r] = m.apply(&self.rows[r]);
        }
        moved_centroids(&mut self.x, &mut self.y, scene.frame_columns(t), moved);
    }

    /// The rows and columns built here (`logged`: the frame's logged columns, whose extents and
    /// tracks never change).
    fn view<'a>(&'a self, logged: FrameColumns<'a>) -> (&'a [AgentState], FrameColumns<'a>) {
        (&self.rows, FrameColumns { x: &self.x, y: &self.y, ..logged })
    }
}

/// Writes into `x` and `y` the centroid columns `logged` with the `moved` rows' positions.
fn moved_centroids(x: &mut Vec<f64>, y: &mut Vec<f64>, logged: FrameColumns<'_>, moved: &[Moved]) {
    x.clear();
    x.extend_from_slice(logged.x);
    y.clear();
    y.extend_from_slice(logged.y);
    for m in moved {
        (x[m.row as usize], y[m.row as usize]) = (m.position.x, m.position.y);
    }
}

/// The simulated frames' rows that left their log, one frame after the other, and the full
/// rows of the changed frames that were asked for.
#[derive(Clone, Debug)]
struct ChangedFrames {
    /// Per frame, the range of its rows in `moved` (empty where every row is the logged one).
    span: Vec<(u32, u32)>,
    moved: Vec<Moved>,
    /// Per frame, its full rows once [`SimulatedAgents::frame`] or
    /// [`SimulatedAgents::frame_columns`] asked for them (the slots made on the first ask).
    full: std::sync::OnceLock<Box<[std::sync::OnceLock<FrameScratch>]>>,
}

impl ChangedFrames {
    /// No frame changed, of a scene of `frames` frames.
    fn new(frames: usize) -> Self {
        ChangedFrames { span: vec![(0, 0); frames], moved: Vec::new(), full: std::sync::OnceLock::new() }
    }

    /// The rows of frame `t` that left their log (none where the frame is the log's).
    fn moved(&self, t: usize) -> &[Moved] {
        let (start, len) = self.span[t];
        &self.moved[start as usize..(start + len) as usize]
    }

    /// Frame `t` in full (`None` where it is the log's), built on the first ask and kept.
    fn full(&self, scene: &Scene, t: usize) -> Option<&FrameScratch> {
        let moved = self.moved(t);
        if moved.is_empty() {
            return None;
        }
        let slots = self.full.get_or_init(|| (0..self.span.len()).map(|_| std::sync::OnceLock::new()).collect());
        Some(slots[t].get_or_init(|| {
            let mut frame = FrameScratch::default();
            frame.build(scene, t, moved);
            frame
        }))
    }

    /// Stores the rows of frame `t` that left their log (`t` after every frame stored before).
    fn store(&mut self, t: usize, moved: &[Moved]) {
        self.span[t] = (self.moved.len() as u32, moved.len() as u32);
        self.moved.extend_from_slice(moved);
    }
}

impl<'s> SimulatedAgents<'s> {
    /// The agents of `scene` at its first frame, as logged, ready to be stepped with `idm`.
    pub fn new(scene: &'s Scene, idm: ReactiveIdm) -> Self {
        SimulatedAgents::starting_at(scene, 0, idm)
    }

    /// The agents of `scene` for a whole simulated ego trajectory (`ego[t]` at frame t): what the
    /// closed loop that produced it had, rebuilt (for metrics and playback).
    pub fn replay(scene: &'s Scene, ego: &[EgoPose], idm: ReactiveIdm) -> Self {
        let mut agents = SimulatedAgents::new(scene, idm);
        let n = ego.len().min(scene.frames.len());
        for t in 0..n.saturating_sub(1) {
            agents.step(&ego[t], t.checked_sub(1).map(|k| &ego[k]));
        }
        agents
    }

    /// The agents of `scene` up to frame `frame` as logged, ready to be stepped from there with
    /// `idm` (an RL episode that starts mid-scene): every reactive agent is on its log.
    pub fn starting_at(scene: &'s Scene, frame: usize, idm: ReactiveIdm) -> Self {
        let frame = frame.min(scene.frames.len().saturating_sub(1));
        let mut tracks = reactive_tracks(scene, &idm);
        for track in tracks.iter_mut().filter(|t| t.spans(frame)) {
            track.start_at(frame, scene.dt_s);
        }
        SimulatedAgents {
            scene,
            tracks,
            changed: ChangedFrames::new(scene.frames.len()),
            now: frame,
            dt: scene.dt_s,
            idm,
            off_log: Vec::new(),
            current_x: Vec::new(),
            current_y: Vec::new(),
            moved_at: Vec::new(),
            next_moved: Vec::new(),
        }
    }

    /// The last simulated frame.
    pub fn now(&self) -> usize {
        self.now
    }

    /// Number of reactive tracks (the others replay their log).
    pub fn reactive_tracks(&self) -> usize {
        self.tracks.len()
    }

    /// The agents at frame `t`, a simulated frame.
    pub fn frame(&self, t: usize) -> &[AgentState] {
        assert!(t <= self.now, "frame {t} is not simulated yet (now {})", self.now);
        match self.changed.full(self.scene, t) {
            Some(full) => &full.rows,
            None => &self.scene.frames[t].agents,
        }
    }

    /// The agents at frame `t` in columns.
    pub fn frame_columns(&self, t: usize) -> FrameColumns<'_> {
        assert!(t <= self.now, "frame {t} is not simulated yet (now {})", self.now);
        let logged = self.scene.frame_columns(t);
        match self.changed.full(self.scene, t) {
            Some(full) => full.view(logged).1,
            None => logged,
        }
    }

    /// The agents at frame `t` as rows and columns ([`SimulatedAgents::frame`] and
    /// [`SimulatedAgents::frame_columns`]), a changed frame built in `scratch` and not kept: for
    /// a reader of every frame once (the metrics), which then holds no second copy of the
    /// scene's rows.
    pub fn frame_in<'a>(&'a self, t: usize, scratch: &'a mut FrameScratch) -> (&'a [AgentState], FrameColumns<'a>) {
        assert!(t <= self.now, "frame {t} is not simulated yet (now {})", self.now);
        let logged = self.scene.frame_columns(t);
        let moved = self.changed.moved(t);
        if moved.is_empty() {
            return (&self.scene.frames[t].agents, logged);
        }
        scratch.build(self.scene, t, moved);
        scratch.view(logged)
    }

    /// Simulates the next frame from the current one and the ego at the current frame (`ego`,
    /// and `previous` a frame before where there is one). The ego's speed is taken from those
    /// two positions (without one before, the logged speed of the frame), so the agents are a
    /// function of the ego's positions and headings alone, as a run's frames file stores them.
    pub fn step(&mut self, ego: &EgoPose, previous: Option<&EgoPose>) {
        let t = self.now;
        let scene = self.scene;
        if t + 1 >= scene.frames.len() {
            return;
        }
        let speed_mps = step_speed(ego.position, previous.map(|p| p.position), self.dt, scene.frames[t].ego.speed_mps);
        let ego_extent = scene.ego_extent;
        let ego_box = ego_extent.at(ego.position, ego.yaw_rad);
        let (dt, idm) = (self.dt, self.idm);
        // Frame t: the log's rows, with those that moved looked up through `moved_at`, and the
        // centroid columns with theirs written in.
        let logged_columns = scene.frame_columns(t);
        let moved_now = self.changed.moved(t);
        let (moved_at, current_x, current_y) = (&mut self.moved_at, &mut self.current_x, &mut self.current_y);
        moved_at.clear();
        let columns = if moved_now.is_empty() {
            logged_columns
        } else {
            moved_at.resize(logged_columns.len(), NOT_MOVED);
            for (k, m) in moved_now.iter().enumerate() {
                moved_at[m.row as usize] = k as u32;
            }
            moved_centroids(current_x, current_y, logged_columns, moved_now);
            FrameColumns { x: current_x, y: current_y, ..logged_columns }
        };
        let current = CurrentRows { logged: &scene.frames[t].agents, moved: moved_now, moved_at };
        // Which rows of frame t are reactive agents off their log (the others are where the log
        // has them).
        let mut moved = std::mem::take(&mut self.next_moved);
        moved.clear();
        let mut off_log = std::mem::take(&mut self.off_log);
        off_log.clear();
        for track in &self.tracks {
            if track.spans(t) && !track.on_log {
                if let Some(r) = track.log.rows[t - track.log.first] {
                    off_log.push(r);
                }
            }
        }
        off_log.sort_unstable();
        let ego_heading = Point::from_heading(ego_box.yaw);
        let ego_velocity = ego_heading * speed_mps;
        // The logged ego's speed measured as the simulated ego's is.
        let logged_ego = (scene.ego_footprint(t), {
            let e = &scene.frames[t].ego;
            let before = t.checked_sub(1).map(|k| scene.frames[k].ego.position);
            Point::from_heading(e.yaw_rad) * step_speed(e.position, before, self.dt, e.speed_mps)
        });
        let ahead =
            |b: &OrientedBox, v: Point| Outline::of(&OrientedBox { center: b.center + v * idm.anticipation_s, ..*b });
        let ego_outline = Outline::of(&ego_box);
        let around = Around {
            current,
            columns,
            logged: &scene.frames[t].agents,
            off_log_rows: &off_log,
            ego: &ego_outline,
            ego_heading,
            ego_velocity,
            ego_ahead: ahead(&ego_box, ego_velocity),
            logged_ego_ahead: ahead(&logged_ego.0, logged_ego.1),
            logged_ego: (Outline::of(&logged_ego.0), logged_ego.1),
        };
        for track in &mut self.tracks {
            if !track.spans(t + 1) {
                continue;
            }
            if t + 1 == track.log.first {
                track.start_at(t + 1, dt);
            } else if track.on_log && track.clear_of(t, &around) {
                // On its log with nothing it could react to in reach: it stays on its log, and its
                // state is the log's (brought up to date when next it is stepped in full).
                debug_assert!(
                    {
                        let mut full = track.clone();
                        full.sync(t, dt);
                        advance(&mut full, t, dt, &idm, &around);
                        full.on_log
                    },
                    "a track clear of everything stays on its log"
                );
                track.stale = true;
            } else {
                track.sync(t, dt);
                advance(track, t, dt, &idm, &around);
            }
            if track.on_log {
                continue;
            }
            if let Some(row_index) = track.log.rows[t + 1 - track.log.first] {
                let (position, yaw_rad) = track.pose();
                moved.push(Moved { row: row_index, position, yaw_rad, v_mps: track.v_mps });
            }
        }
        self.off_log = off_log;
        // The frame is the log's unless a row left it: then those rows are stored.
        if !moved.is_empty() {
            self.changed.store(t + 1, &moved);
        }
        self.next_moved = moved;
        self.now = t + 1;
    }
}

/// The ego's speed at a frame as the agents measure it: from its position a frame `before`
/// (`dt` s earlier) where there is one, else `fallback` (the logged speed of the frame).
fn step_speed(now: Point, before: Option<Point>, dt: f64, fallback: f64) -> f64 {
    before.map_or(fallback, |b| now.distance(b) / dt)
}

/// The simulated rows of a frame: the log's, but for those that moved.
#[derive(Clone, Copy)]
struct CurrentRows<'a> {
    logged: &'a [AgentState],
    moved: &'a [Moved],
    /// Per row, its entry in `moved` (`NOT_MOVED` where it is the log's); empty where none moved.
    moved_at: &'a [u32],
}

impl CurrentRows<'_> {
    /// Row `r` as simulated.
    fn row(&self, r: usize) -> std::borrow::Cow<'_, AgentState> {
        match self.moved_at.get(r) {
            Some(&k) if k != NOT_MOVED => std::borrow::Cow::Owned(self.moved[k as usize].apply(&self.logged[r])),
            _ => std::borrow::Cow::Borrowed(&self.logged[r]),
        }
    }
}

/// What a reactive track looks at in frame t.
struct Around<'a> {
    /// The simulated rows, and their columns.
    current: CurrentRows<'a>,
    columns: FrameColumns<'a>,
    /// The logged rows (the same tracks in the same order).
    logged: &'a [AgentState],
    /// Rows of reactive agents off their log, ascending.
    off_log_rows: &'a [u32],
    ego: &'a Outline,
    /// The logged ego's box at this frame and its velocity.
    logged_ego: (Outline, Point),
    /// The ego's unit heading and velocity.
    ego_heading: Point,
    ego_velocity: Point,
    /// The ego's box and the logged ego's where they will be [`ReactiveIdm::anticipation_s`]
    /// later at their velocities.
    ego_ahead: Outline,
    logged_ego_ahead: Outline,
}

/// What the corridor test reads of a box, worked out once: the ego's boxes are tested by every
/// track that looks at them in a frame.
#[derive(Clone, Copy, Debug)]
struct Outline {
    center: Point,
    /// [`OrientedBox::bounding_radius`].
    radius: f64,
    /// [`OrientedBox::corners`].
    corners: [Point; 4],
}

impl Outline {
    fn of(b: &OrientedBox) -> Self {
        Outline { center: b.center, radius: b.bounding_radius(), corners: b.corners() }
    }
}

/// A box in the corridor test: one outlined already, or one whose outline is worked out only if
/// it comes near.
#[derive(Clone, Copy)]
enum Shape<'b> {
    Outline(&'b Outline),
    Box(&'b OrientedBox),
}

impl Shape<'_> {
    /// The centre and the radius of the disc that holds the box.
    fn disc(self) -> (Point, f64) {
        match self {
            Shape::Outline(o) => (o.center, o.radius),
            Shape::Box(b) => (b.center, b.bounding_radius()),
        }
    }

    fn corners(self) -> [Point; 4] {
        match self {
            Shape::Outline(o) => o.corners,
            Shape::Box(b) => b.corners(),
        }
    }
}

/// One step of a reactive track from frame `t` to `t + 1`.
fn advance(track: &mut Track, t: usize, dt: f64, idm: &ReactiveIdm, around: &Around<'_>) {
    let (s, v) = (track.s_m, track.v_mps);
    let log_next = track.log_arc(t + 1);
    let lag = (track.log_arc(t) - s).max(0.0);
    // Closing the lag at least a little faster than the log, so that it ends on the log rather
    // than approaching it for ever.
    let catch_up = if lag > 0.0 { (lag / idm.catch_up_s).clamp(MIN_CATCH_UP_MPS, idm.catch_up_mps) } else { 0.0 };
    let wanted = track.log_speed(t, dt) + catch_up;
    let mut accel = (wanted - v) / dt;
    if !track.on_log {
        accel = accel.clamp(-idm.max_brake_mps2, idm.accel_mps2);
    }
    if let Some((gap, lead)) = obstacle_ahead(track, t, idm, around) {
        accel = accel.min(idm.interaction_mps2(v, lead, gap));
    }
    let v_next = (v + accel * dt).max(0.0);
    let s_next = s + v_next * dt;
    // Never ahead of the log: a gap closed lands on it again.
    if s_next >= log_next - 1e-9 {
        track.move_to(log_next);
        track.v_mps = track.log_speed(t + 1, dt).max(0.0);
        track.on_log = true;
    } else {
        track.move_to(s_next);
        track.v_mps = v_next;
        track.on_log = false;
    }
}

/// The nearest obstacle ahead of `track` on its path within its corridor: the gap to it (from
/// the agent's front, m) and its speed along the path (m/s).
///
/// An agent off its log reacts to everything ahead. An agent on its log reacts only to what is
/// nearer on its path than it was in the log (the log already settled how it passes the rest):
/// the ego or another agent that is off the log in its way. Two tracks whose logged boxes overlap
/// now never block each other (one vehicle tracked twice, or tracking noise).
fn obstacle_ahead(track: &mut Track, t: usize, idm: &ReactiveIdm, around: &Around<'_>) -> Option<(f64, f64)> {
    let Around {
        current,
        columns,
        logged,
        off_log_rows,
        ego,
        logged_ego,
        ego_heading,
        ego_velocity,
        ego_ahead,
        logged_ego_ahead,
    } = *around;
    let own_row = track.log.rows.get(t.wrapping_sub(track.log.first)).copied().flatten();
    let position = track.position();
    let reach = idm.lookahead_m(track.v_mps);
    let half_length = track.log.half_length_m;
    let half_width = track.log.half_width_m;
    let length = reach + half_length + CORRIDOR_MARGIN_M;
    // An agent on its log looks only at the ego and at the agents off their log; where none of
    // them is within the path's length of it (every point of the stretch ahead is), nothing can
    // be in its corridor, and the stretch is not even built.
    let within = |c: Point, r: f64| (c - position).norm2() <= (length + half_width + r).powi(2);
    if track.on_log
        && !within(ego.center, ego.radius)
        && !within(ego_ahead.center, ego.radius)
        && !off_log_rows.iter().any(|&r| {
            let r = r as usize;
            within(Point::new(columns.x[r], columns.y[r]), columns.half_sides[r])
        })
    {
        return None;
    }
    let window = track.window(track.s_m + length, position);
    let dir = window.dir;
    let same_way = idm.same_way_rad.cos();
    // The gap along the path from the agent's front to a box in its corridor.
    let gap_to = |shape: Shape<'_>| -> Option<f64> {
        let (center, radius) = shape.disc();
        if !window.may_reach(center, radius + half_width) {
            return None;
        }
        let [c0, c1, c2, c3] = shape.corners();
        let mut along_min = f64::INFINITY;
        let (mut left, mut right, mut in_corridor) = (false, false, false);
        for (along, lateral) in track.along(&window, &[c0, c1, c2, c3, center]).into_iter().flatten() {
            along_min = along_min.min(along);
            in_corridor |= lateral.abs() <= half_width;
            left |= lateral > 0.0;
            right |= lateral < 0.0;
        }
        // A box across the corridor has corners on both sides of it.
        (in_corridor || (left && right)).then_some(along_min - half_length)
    };
    let mut nearest: Option<(f64, f64)> = None;
    // `heading` is the unit vector of the obstacle's heading, `velocity` its velocity, `was` its
    // box in the log at this frame.
    let mut consider = |bx: Shape<'_>, velocity: Point, heading: Point, any_heading: bool, was: Shape<'_>| {
        if !any_heading && heading.dot(dir) < same_way {
            return;
        }
        let Some(gap) = gap_to(bx) else { return };
        if gap > reach || nearest.is_some_and(|(g, _)| g <= gap) {
            return;
        }
        if track.on_log && gap_to(was).is_some_and(|logged_gap| gap >= logged_gap - 0.05) {
            return;
        }
        nearest = Some((gap, velocity.dot(dir)));
    };
    consider(Shape::Outline(ego), ego_velocity, ego_heading, true, Shape::Outline(&logged_ego.0));
    // Where the ego will be at its velocity a little later: a cut-in is braked for before the
    // ego is in the corridor, not once it is.
    consider(Shape::Outline(&ego_ahead), ego_velocity, ego_heading, true, Shape::Outline(&logged_ego_ahead));
    // On the log, an agent on its log too is where the log has it: nothing to react to, so only
    // the rows off their log are looked at.
    let (listed, all): (&[u32], usize) = if track.on_log { (off_log_rows, 0) } else { (&[], columns.len()) };
    for r in listed.iter().map(|&r| r as usize).chain(0..all) {
        // The cheap test on the columns' centre and half-sides first: most rows are nowhere near.
        if !window.may_reach(Point::new(columns.x[r], columns.y[r]), columns.half_sides[r] + half_width) {
            continue;
        }
        let a = current.row(r);
        if a.track_id == track.log.track_id {
            continue;
        }
        let was = logged[r].footprint();
        if own_row.is_some_and(|own| logged[own as usize].footprint().overlaps(&was)) {
            continue;
        }
        let v = a.velocity_mps;
        let heading = if v.norm2() > 1e-6 { v * (1.0 / v.norm()) } else { Point::from_heading(a.yaw_rad) };
        consider(Shape::Box(&a.footprint()), v, heading, false, Shape::Box(&was));
    }
    nearest
}

/// The tracks of `scene` that react, on their log from their first frame: the scene's moving
/// tracks ([`Scene::moving_paths`], found once per scene).
fn reactive_tracks<'s>(scene: &'s Scene, idm: &ReactiveIdm) -> Vec<Track<'s>> {
    scene
        .moving_paths()
        .iter()
        .map(|path| Track {
            log: LogView::of(path, idm),
            s_m: 0.0,
            v_mps: 0.0,
            on_log: true,
            window_end: 0,
            at: PathIndex::default(),
            stale: false,
        })
        .collect()
}

/// Mean distance of the reactive agents to their logged positions over the first `frames`
/// frames (at most those simulated), m, and the number of (frame, agent) rows it is taken over;
/// `None` with no reactive row.
pub fn mean_log_deviation_m(scene: &Scene, agents: &SimulatedAgents<'_>, frames: usize) -> Option<(f64, usize)> {
    let mut total = 0.0;
    let mut rows = 0;
    for track in &agents.tracks {
        for (k, cell) in track.log.rows.iter().enumerate() {
            let t = track.log.first + k;
            if t > agents.now || t >= frames {
                break;
            }
            let Some(r) = cell else { continue };
            rows += 1;
            // A row where the log has it adds a distance of 0 (which leaves the sum as it is),
            // so only the rows that moved are measured.
            if let Some(m) = agents.changed.moved(t).iter().find(|m| m.row == *r) {
                total += m.position.distance(scene.frames[t].agents[*r as usize].centroid);
            }
        }
    }
    (rows > 0).then(|| (total / rows as f64, rows))
}

#[cfg(test)]
mod tests {
    use scenarios::{AgentKind, EgoState, Extent, Frame};

    use super::*;

    const DT: f64 = 0.1;
    const FRAMES: usize = 150;

    fn car(id: u64, x: f64, speed: f64) -> AgentState {
        AgentState {
            track_id: id,
            kind: AgentKind::Car,
            centroid: Point::new(x, 0.0),
            yaw_rad: 0.0,
            extent: Extent { length_m: 4.5, width_m: 1.8 },
            velocity_mps: Point::new(speed, 0.0),
        }
    }

    /// A straight road along x: the logged ego drives off ahead at 12 m/s from x = 60; car 1
    /// follows at 10 m/s from x = 0; a pedestrian stands at the kerb and car 2 is parked.
    fn road() -> Scene {
        road_of(FRAMES)
    }

    fn road_of(frames: usize) -> Scene {
        let frames = (0..frames)
            .map(|k| {
                let t = k as f64 * DT;
                let mut ped = car(3, 30.0, 0.0);
                ped.kind = AgentKind::Pedestrian;
                ped.centroid.y = 5.0;
                let mut parked = car(2, 200.0, 0.0);
                parked.centroid.y = -3.5;
                Frame {
                    timestamp_s: t,
                    ego: EgoState { position: Point::new(60.0 + 12.0 * t, 0.0), yaw_rad: 0.0, speed_mps: 12.0 },
                    agents: vec![ped, car(1, 10.0 * t, 10.0), parked],
                    traffic_lights: vec![],
                }
            })
            .collect();
        Scene::hand_built("road", DT, None, frames)
    }

    fn logged_ego(scene: &Scene) -> Vec<EgoPose> {
        scene.frames.iter().map(|f| EgoPose::from(&f.ego)).collect()
    }

    #[test]
    fn only_moving_vehicles_react() {
        let scene = road();
        let agents = SimulatedAgents::new(&scene, ReactiveIdm::DEFAULT);
        assert_eq!(agents.reactive_tracks(), 1, "the pedestrian and the parked car replay their log");
        assert_eq!(agents.tracks[0].log.track_id, 1);
    }

    #[test]
    fn unobstructed_agents_are_their_log_to_the_bit() {
        let scene = road();
        let agents = SimulatedAgents::replay(&scene, &logged_ego(&scene), ReactiveIdm::DEFAULT);
        assert_eq!(agents.now(), FRAMES - 1);
        for t in 0..FRAMES {
            assert_eq!(agents.frame(t), scene.frames[t].agents.as_slice(), "frame {t}");
        }
        assert_eq!(mean_log_deviation_m(&scene, &agents, FRAMES), Some((0.0, FRAMES)));
    }

    #[test]
    fn an_agent_stops_behind_a_stopped_ego_at_its_gap_and_goes_on_when_it_leaves() {
        let scene = road();
        let idm = ReactiveIdm::DEFAULT;
        // The ego stands at x = 60 until frame 100, then drives off at 10 m/s.
        let ego: Vec<EgoPose> = (0..FRAMES)
            .map(|k| {
                let x = 60.0 + 10.0 * DT * k.saturating_sub(100) as f64;
                EgoPose { position: Point::new(x, 0.0), yaw_rad: 0.0, speed_mps: if k < 100 { 0.0 } else { 10.0 } }
            })
            .collect();
        let agents = SimulatedAgents::replay(&scene, &ego, idm);
        let gap =
            |t: usize| ego[t].position.x - 0.5 * Extent::L5KIT_EGO.length_m - agents.frame(t)[1].centroid.x - 2.25;
        for t in 0..FRAMES {
            assert!(gap(t) > 0.5, "frame {t}: the agent keeps off the ego (gap {:.2} m)", gap(t));
        }
        // Stopped before the ego leaves, at about its standstill gap.
        let standing = agents.frame(99)[1].speed_mps();
        assert!(standing < 0.05, "stopped ({standing} m/s)");
        assert!((gap(99) - idm.min_gap_m).abs() < 1.0, "at its gap ({:.2} m, s0 {})", gap(99), idm.min_gap_m);
        // It follows once the ego drives off, and other rows are untouched throughout.
        assert!(agents.frame(FRAMES - 1)[1].centroid.x > agents.frame(100)[1].centroid.x + 3.0);
        assert_eq!(agents.frame(80)[0], scene.frames[80].agents[0]);
        assert_eq!(agents.frame(80)[2], scene.frames[80].agents[2]);
        // Columns hold the simulated rows, and a frame built in a scratch is the kept one.
        let c = agents.frame_columns(99);
        assert_eq!(c.x[1], agents.frame(99)[1].centroid.x);
        let mut scratch = FrameScratch::default();
        let mut changed = 0;
        for t in 0..FRAMES {
            let (rows, columns) = agents.frame_in(t, &mut scratch);
            assert_eq!(rows, agents.frame(t), "frame {t}");
            let kept = agents.frame_columns(t);
            assert_eq!((columns.x, columns.y, columns.half_sides), (kept.x, kept.y, kept.half_sides), "frame {t}");
            assert!(rows.iter().zip(columns.x).all(|(r, x)| r.centroid.x == *x), "frame {t}");
            changed += usize::from(rows != scene.frames[t].agents.as_slice());
        }
        assert!(changed > 50, "the agent is off its log in most frames ({changed})");
        // The IDM's own braking: never harder than its bound.
        for t in 1..FRAMES - 1 {
            let (v0, v1) = (agents.frame(t)[1].speed_mps(), agents.frame(t + 1)[1].speed_mps());
            assert!((v1 - v0) / DT >= -idm.max_brake_mps2 - 1e-9, "frame {t}");
        }
    }

    #[test]
    fn an_agent_far_from_everything_is_skipped_and_still_stops_behind_the_ego_it_reaches() {
        // The ego stands at x = 130, out of the agent's reach at first (it starts at x = 0).
        let scene = road_of(200);
        let idm = ReactiveIdm::DEFAULT;
        let ego = EgoPose { position: Point::new(130.0, 0.0), yaw_rad: 0.0, speed_mps: 0.0 };
        let mut agents = SimulatedAgents::new(&scene, idm);
        let mut skipped = Vec::new();
        for _ in 0..scene.frames.len() - 1 {
            agents.step(&ego, Some(&ego));
            skipped.push(agents.tracks[0].stale);
        }
        let far = |t: usize| 130.0 - scene.frames[t].agents[1].centroid.x > agents.tracks[0].log.clear_reach_m + 3.0;
        assert!(far(0) && skipped[0], "skipped while far from the ego");
        assert!((0..skipped.len()).all(|t| !far(t) || skipped[t]), "skipped in every frame it is far");
        assert!(!skipped[skipped.len() - 1], "stepped in full once near");
        // Where it was skipped it is its log; then it stops behind the ego at its gap.
        for (t, _) in skipped.iter().enumerate().filter(|(_, s)| **s) {
            assert_eq!(agents.frame(t + 1)[1], scene.frames[t + 1].agents[1], "frame {}", t + 1);
        }
        let last = scene.frames.len() - 1;
        let gap = 130.0 - 0.5 * Extent::L5KIT_EGO.length_m - agents.frame(last)[1].centroid.x - 2.25;
        assert!(agents.frame(last)[1].speed_mps() < 0.05, "stopped");
        assert!((gap - idm.min_gap_m).abs() < 1.0, "at its gap ({gap:.2} m, s0 {})", idm.min_gap_m);
    }

    #[test]
    fn a_lagging_agent_closes_the_gap_to_its_log_and_lands_on_it() {
        let frames = 400;
        let scene = road_of(frames);
        // The ego blocks the road at x = 40 for 5 s, then vanishes far off the road.
        let ego: Vec<EgoPose> = (0..frames)
            .map(|k| {
                let p = if k < 50 { Point::new(40.0, 0.0) } else { Point::new(-500.0, 500.0) };
                EgoPose { position: p, yaw_rad: 0.0, speed_mps: 0.0 }
            })
            .collect();
        let agents = SimulatedAgents::replay(&scene, &ego, ReactiveIdm::DEFAULT);
        let lag = |t: usize| scene.frames[t].agents[1].centroid.x - agents.frame(t)[1].centroid.x;
        assert!(lag(50) > 10.0, "held up ({:.1} m behind its log)", lag(50));
        let back = (51..frames).find(|&t| lag(t) == 0.0).expect("back on its log within the scene");
        assert!(agents.frame(back)[1] == scene.frames[back].agents[1], "the logged row itself");
        assert!((51..back).all(|t| lag(t) > 0.0), "never ahead of its log");
    }

    #[test]
    fn interaction_brakes_only_inside_the_desired_gap() {
        let idm = ReactiveIdm::DEFAULT;
        // At 10 m/s behind a leader at 10 m/s, the desired gap is s0 + vT = 9.5 m.
        assert!(idm.interaction_mps2(10.0, 10.0, 9.5).abs() < 1e-12);
        assert!(idm.interaction_mps2(10.0, 10.0, 30.0) > 1.5);
        assert!(idm.interaction_mps2(10.0, 10.0, 5.0) < -1.0);
        assert_eq!(idm.interaction_mps2(10.0, 0.0, 0.0), -idm.max_brake_mps2);
    }
}
