//! The vectorized observation of Urban Driver (l5kit's `EgoDatasetVectorized`), built from what
//! a planner may see.
//!
//! One observation is a set of [`ELEMENTS`] polylines of [`POINTS`] points with [`FEATURES`]
//! features each, in the current ego frame (metres and radians, f32), with a per-point
//! availability and a per-element type index:
//!
//! | elements | what | points | features |
//! |---|---|---|---|
//! | 0 | the ego: now, and the previous frame | 2 of 20 used | x, y, yaw |
//! | 1…30 | the 30 nearest other agents within 35 m, over the last 4 frames (newest first) | 4 of 20 | x, y, yaw |
//! | 31…60 | up to 30 lanes within 35 m, the route's first, then the nearest: centerline resampled to 20 points | 20 | x, y, speed limit (m/s, 0 unknown) |
//! | 61…80 | the 20 nearest crosswalks within 35 m: polygon vertices | ≤ 20 | x, y, 0 |
//!
//! Lane points farther than 35 m from the ego are unavailable (as l5kit). Types extend l5kit's
//! global-graph embedding: 0 ego; 1 other agent, 2 car, 3 cyclist, 4 pedestrian; lanes 5 + light
//! (5 unknown, 6 green, 7 yellow, 8 red, 9 no control); 10 crosswalk; 11 a lane ending at a stop
//! sign, 12 at a yield sign; a lane of the ego's route is its kind's type + 8 (13…20), and 21
//! where it is a junction lane whose movement is blocked now (a pedestrian on a crosswalk it
//! crosses, a vehicle on a lane it conflicts with: [`scenarios::right_of_way`]). Buses and
//! trucks are type 1, as l5kit's VAN/TRUCK. Differences from l5kit, all deliberate: agents are
//! chosen nearest first with ties broken by track id (l5kit takes a Python set's order),
//! crosswalks nearest first (l5kit: map order), lanes are the map's centerlines (l5kit: the mean
//! of its boundaries), and stop and yield control, speed limits and the route (where the planner
//! is shown it) are in the input (l5kit has none of them).

use harness::kinematics::{EgoPose, LocalFrame};
use harness::EgoView;
use rayon::prelude::*;
use scenarios::columns::FrameColumns;
use scenarios::{AgentKind, AgentState, LaneLight, LightState, Map, Neighbourhood, Scene, TrafficControl};

/// Elements per observation: ego, agents, lanes, crosswalks.
pub const ELEMENTS: usize = 1 + AGENTS + LANES + CROSSWALKS;
/// Points per element.
pub const POINTS: usize = 20;
/// Features per point: x, y, yaw (or 0 for map elements).
pub const FEATURES: usize = 3;
/// Other agents kept.
pub const AGENTS: usize = 30;
/// Frames of agent history, the current one included.
pub const AGENT_FRAMES: usize = 4;
/// Frames of ego history, the current one included (Urban Driver: `history_num_frames_ego` 1).
pub const EGO_FRAMES: usize = 2;
/// Lanes kept.
pub const LANES: usize = 30;
/// Crosswalks kept.
pub const CROSSWALKS: usize = 20;
/// Retrieval radius for agents, lanes and crosswalks, m.
pub const RADIUS_M: f64 = 35.0;
/// Number of type indices ([`type_index`]).
pub const TYPES: i64 = 22;
/// What a lane of the route adds to its type.
pub const ROUTE_TYPE_OFFSET: i64 = 8;
/// The type of a junction lane of the route whose movement is blocked now
/// ([`scenarios::right_of_way::movement_blocked`]: a pedestrian on a crosswalk it crosses, or a
/// vehicle on a lane it conflicts with), in place of its own: what the drivers of the log wait
/// for where their way ahead is clear.
pub const BLOCKED_MOVEMENT_TYPE: i64 = 21;

/// First element index of each group.
pub const FIRST_AGENT: usize = 1;
/// First lane element.
pub const FIRST_LANE: usize = FIRST_AGENT + AGENTS;
/// First crosswalk element.
pub const FIRST_CROSSWALK: usize = FIRST_LANE + LANES;

/// A pose in the world: position and heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldPose {
    /// Position, m.
    pub x: f64,
    /// Position, m.
    pub y: f64,
    /// Heading, rad.
    pub yaw_rad: f64,
}

impl WorldPose {
    /// The logged ego of `scene` at frame `t`.
    pub fn of_log(scene: &Scene, t: usize) -> Self {
        let e = &scene.frames[t].ego;
        WorldPose { x: e.position.x, y: e.position.y, yaw_rad: e.yaw_rad }
    }

    /// The position and heading of a harness pose.
    pub fn of(p: &EgoPose) -> Self {
        WorldPose { x: p.position.x, y: p.position.y, yaw_rad: p.yaw_rad }
    }

    /// The pose as the harness's [`EgoPose`] (speed 0), for its frame transforms.
    pub fn ego_pose(self) -> EgoPose {
        EgoPose { position: scenarios::Point::new(self.x, self.y), yaw_rad: self.yaw_rad, speed_mps: 0.0 }
    }
}

/// Everything an observation is built from, at one frame of one scene.
pub struct ObsInput<'a> {
    /// The ego now.
    pub ego: WorldPose,
    /// The ego one frame earlier. At a scene's first frame, which has none, the constructors
    /// put it a step behind at the current speed ([`step_behind`]), so that a network trained
    /// with the ego history sees one at every frame of a closed loop.
    pub ego_prev: Option<WorldPose>,
    /// The ego's current speed, m/s.
    pub speed_mps: f64,
    /// Other agents at frames t, t−1, t−2, t−3 (`None` before the scene starts).
    pub agents: [Option<&'a [AgentState]>; AGENT_FRAMES],
    /// The same rows in columns ([`scenarios::columns`]), for choosing the nearest agents.
    pub agent_columns: [Option<FrameColumns<'a>>; AGENT_FRAMES],
    /// Traffic lights now.
    pub lights: &'a [LaneLight],
    /// The map.
    pub map: &'a Map,
    /// The lanes of the ego's route, in order (empty where the planner is not shown it).
    pub route: &'a [scenarios::LaneId],
}

impl<'a> ObsInput<'a> {
    /// What a planner sees in closed loop: its own simulated ego and the logged agents.
    pub fn from_view(view: &'a EgoView<'a>) -> Self {
        let h = view.ego_history();
        let t = view.frame_index();
        ObsInput {
            ego: WorldPose::of(view.ego()),
            ego_prev: Some(if h.len() >= 2 {
                WorldPose::of(&h[h.len() - 2])
            } else {
                step_behind(WorldPose::of(view.ego()), view.ego().speed_mps, view.dt_s())
            }),
            speed_mps: view.ego().speed_mps,
            agents: std::array::from_fn(|k| t.checked_sub(k).and_then(|f| view.agents_at(f))),
            agent_columns: std::array::from_fn(|k| t.checked_sub(k).and_then(|f| view.agent_columns_at(f))),
            lights: view.traffic_lights(),
            map: view.map(),
            route: view.route(),
        }
    }

    /// The same input with the route shown or hidden ([`crate::Profile::route`], as
    /// `bench run --route`).
    pub fn with_route(mut self, shown: bool) -> Self {
        if !shown {
            self.route = &[];
        }
        self
    }

    /// The logged scene at frame `t`, the logged ego included (training samples).
    pub fn from_log(scene: &'a Scene, t: usize) -> Self {
        let prev = t.checked_sub(1).map(|k| WorldPose::of_log(scene, k));
        Self::at_frame(scene, t, WorldPose::of_log(scene, t), prev, scene.frames[t].ego.speed_mps)
    }

    /// The same input with the agents of frames t, t−1, … taken from `agents` (a closed loop's
    /// reactive agents, simulated at least to `t`) where given.
    pub fn with_agents_of(mut self, agents: Option<&'a harness::agents::SimulatedAgents<'a>>, t: usize) -> Self {
        if let Some(a) = agents {
            self.agents = std::array::from_fn(|k| t.checked_sub(k).map(|f| a.frame(f)));
            self.agent_columns = std::array::from_fn(|k| t.checked_sub(k).map(|f| a.frame_columns(f)));
        }
        self
    }

    /// Frame `t` of `scene` (its logged agents, lights and map) seen from an ego at `ego` (and
    /// `ego_prev` one frame before) driving at `speed_mps`: the RL training episodes' states.
    pub fn at_frame(scene: &'a Scene, t: usize, ego: WorldPose, ego_prev: Option<WorldPose>, speed_mps: f64) -> Self {
        ObsInput {
            ego,
            ego_prev: Some(ego_prev.unwrap_or_else(|| step_behind(ego, speed_mps, scene.dt_s))),
            speed_mps,
            agents: std::array::from_fn(|k| t.checked_sub(k).map(|f| scene.frames[f].agents.as_slice())),
            agent_columns: std::array::from_fn(|k| t.checked_sub(k).map(|f| scene.frame_columns(f))),
            lights: &scene.frames[t].traffic_lights,
            map: &scene.map,
            route: scene.route(),
        }
    }
}

/// The pose a step of `dt_s` behind `ego` at `speed_mps` along its heading: the ego one frame
/// before a scene's first frame, at constant velocity.
pub fn step_behind(ego: WorldPose, speed_mps: f64, dt_s: f64) -> WorldPose {
    let back = speed_mps.max(0.0) * dt_s;
    WorldPose { x: ego.x - back * ego.yaw_rad.cos(), y: ego.y - back * ego.yaw_rad.sin(), yaw_rad: ego.yaw_rad }
}

/// A chosen agent's sort key and what an observation keeps of it: (distance, age, track id,
/// kind, dense track index).
type Candidate = (f64, usize, u64, AgentKind, u32);

/// Working memory for choosing an observation's agents, kept per batch slot so that a batch
/// rebuilt frame after frame allocates nothing for it. Between uses every `place` entry is
/// `u32::MAX` and every `element` entry 0, whatever the length.
#[derive(Clone, Debug, Default)]
struct AgentScratch {
    /// Per dense track, its place in `nearest`.
    place: Vec<u32>,
    /// Each track's nearest sighting; after [`ObsInput::choose_agents`], the chosen ones in order.
    nearest: Vec<Candidate>,
    /// Per dense track, the element of a chosen track (0 for a track not chosen).
    element: Vec<u8>,
}

impl ObsInput<'_> {
    /// What [`select_agents`] gives for this input, found through the agents' columns: each
    /// track's nearest sighting is kept by its dense index, and only those (not every sighting)
    /// are sorted. Also returns, for each chosen agent, its dense track index.
    pub fn select_agents(&self) -> Vec<(u64, AgentKind, u32)> {
        let mut scratch = AgentScratch::default();
        self.choose_agents(&mut scratch).iter().map(|&(_, _, id, kind, dense)| (id, kind, dense)).collect()
    }

    /// [`ObsInput::select_agents`] in `scratch`'s memory: the chosen agents, nearest first.
    fn choose_agents<'s>(&self, scratch: &'s mut AgentScratch) -> &'s [Candidate] {
        let centre = scenarios::Point::new(self.ego.x, self.ego.y);
        // Per dense track, its place in `nearest`; each entry the track's least (distance, age),
        // the first such sighting in scan order (the plain sort is stable, so it keeps that one).
        let AgentScratch { place, nearest, .. } = scratch;
        nearest.clear();
        for (age, (rows, columns)) in self.agents.iter().zip(&self.agent_columns).enumerate() {
            let (Some(rows), Some(c)) = (rows, columns) else { continue };
            for r in 0..c.len() {
                let (dx, dy) = (c.x[r] - centre.x, c.y[r] - centre.y);
                if dx.abs() >= RADIUS_M || dy.abs() >= RADIUS_M {
                    continue;
                }
                // The distance is the square root of `d2` (as `Point::distance` computes it);
                // at or beyond 35² it is at least 35 (the root is monotone), so the root is
                // only taken for the rows that may be kept.
                let d2 = dx * dx + dy * dy;
                if d2 >= RADIUS_M * RADIUS_M {
                    continue;
                }
                let d = d2.sqrt();
                if d >= RADIUS_M || d.is_nan() {
                    continue;
                }
                let dense = c.track[r];
                if dense as usize >= place.len() {
                    place.resize(dense as usize + 1, u32::MAX);
                }
                match place[dense as usize] {
                    u32::MAX => {
                        place[dense as usize] = nearest.len() as u32;
                        nearest.push((d, age, rows[r].track_id, rows[r].kind, dense));
                    }
                    k => {
                        let kept = &mut nearest[k as usize];
                        if d.total_cmp(&kept.0).then(age.cmp(&kept.1)).is_lt() {
                            *kept = (d, age, rows[r].track_id, rows[r].kind, dense);
                        }
                    }
                }
            }
        }
        // Every track met is in `nearest`: clear their places for the next use.
        for n in nearest.iter() {
            place[n.4 as usize] = u32::MAX;
        }
        let order = |x: &Candidate, y: &Candidate| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2));
        if nearest.len() > AGENTS {
            nearest.select_nth_unstable_by(AGENTS - 1, order);
            nearest.truncate(AGENTS);
        }
        nearest.sort_unstable_by(order);
        nearest
    }
}

/// The type index of an agent kind.
pub fn agent_type(kind: AgentKind) -> i64 {
    match kind {
        AgentKind::Car => 2,
        AgentKind::Cyclist => 3,
        AgentKind::Pedestrian => 4,
        AgentKind::Bus | AgentKind::Truck | AgentKind::Other => 1,
    }
}

/// The type index of a lane off the route (add [`ROUTE_TYPE_OFFSET`] for one on it): a signalised
/// lane 5 + its light (5 unknown, 6 green, 7 yellow, 8 red), an uncontrolled lane 9, a lane
/// ending at a stop sign 11, at a yield sign 12.
pub fn lane_type(control: TrafficControl, light: Option<LightState>) -> i64 {
    match control {
        TrafficControl::Signal => match light {
            Some(LightState::Green) => 6,
            Some(LightState::Yellow) => 7,
            Some(LightState::Red) => 8,
            Some(LightState::Unknown) | None => 5,
        },
        TrafficControl::None => 9,
        TrafficControl::Stop => 11,
        TrafficControl::Yield => 12,
    }
}

/// The type index of an element of a group: see the module documentation (`lane` is the lane's
/// [`lane_type`] and whether it is on the route).
pub fn type_index(element: usize, agent_kind: Option<AgentKind>, lane: (i64, bool)) -> i64 {
    if element == 0 {
        0
    } else if element < FIRST_LANE {
        agent_kind.map(agent_type).unwrap_or(1)
    } else if element < FIRST_CROSSWALK {
        lane.0 + if lane.1 { ROUTE_TYPE_OFFSET } else { 0 }
    } else {
        10
    }
}

/// A batch of observations, flat and row-major, ready to become tensors.
#[derive(Clone, Debug, Default)]
pub struct ObservationBatch {
    /// Number of observations.
    pub len: usize,
    /// `[len, ELEMENTS, POINTS, FEATURES]` f32: x, y (m) and yaw (rad) in the ego frame.
    /// [`ObservationBatch::rebuild`] clears only the points its last build wrote, so a point
    /// written by hand stays until the batch is built afresh.
    pub points: Vec<f32>,
    /// `[len, ELEMENTS, POINTS]`: 1 where the point exists, else 0. Bytes, not the model's f32:
    /// a quarter of the memory to write per frame; [`crate::model::observation_tensors`] widens
    /// them.
    pub avail: Vec<u8>,
    /// `[len, ELEMENTS]`: the type index of each element (below [`TYPES`]), widened to the
    /// model's i64 by [`crate::model::observation_tensors`].
    pub types: Vec<u8>,
    /// `[len]` f32: the ego's current speed, m/s.
    pub speed_mps: Vec<f32>,
    /// Per observation, the map elements near where it was last built: a batch rebuilt frame
    /// after frame for the same scenes finds lanes and crosswalks without a walk down the
    /// map's box tree each frame ([`Neighbourhood`]; the observations are the same either way).
    near: Vec<Neighbourhood>,
    /// Per observation, the memory its agents are chosen in.
    scratch: Vec<AgentScratch>,
    /// Per observation and element, how many leading points its last build may have written:
    /// a rebuild zeroes those, not the whole 21 KB. Most of an observation (the points beyond an
    /// agent's 4 frames, lanes and crosswalks out of reach, slots with no agent) is never
    /// written, so a batch rebuilt frame after frame does not pass over it at all.
    written: Vec<[u8; ELEMENTS]>,
}

/// Batches are equal when their observations are (whatever their neighbourhoods and scratch
/// memory hold).
impl PartialEq for ObservationBatch {
    fn eq(&self, other: &Self) -> bool {
        (self.len, &self.points, &self.avail, &self.types, &self.speed_mps)
            == (other.len, &other.points, &other.avail, &other.types, &other.speed_mps)
    }
}

/// Values per observation of each field.
const POINT_LEN: usize = ELEMENTS * POINTS * FEATURES;
const AVAIL_LEN: usize = ELEMENTS * POINTS;

impl ObservationBatch {
    /// A batch of `len` empty observations (nothing available).
    pub fn zeros(len: usize) -> Self {
        ObservationBatch {
            len,
            points: vec![0.0; len * POINT_LEN],
            avail: vec![0; len * AVAIL_LEN],
            types: vec![0; len * ELEMENTS],
            speed_mps: vec![0.0; len],
            near: Vec::new(),
            scratch: Vec::new(),
            written: Vec::new(),
        }
    }

    /// Builds one observation per input, in parallel; the result does not depend on the
    /// thread count.
    pub fn build(inputs: &[ObsInput<'_>]) -> Self {
        let mut b = Self::default();
        b.rebuild(inputs);
        b
    }

    /// [`ObservationBatch::build`] into this batch, reusing its memory: a planner that keeps one
    /// batch across frames does not allocate (and fault in) a fresh 26 KB per scene each frame.
    pub fn rebuild(&mut self, inputs: &[ObsInput<'_>]) {
        let n = inputs.len();
        self.len = n;
        self.points.resize(n * POINT_LEN, 0.0);
        self.speed_mps.resize(n, 0.0);
        self.avail.resize(n * AVAIL_LEN, 0);
        self.types.resize(n * ELEMENTS, 0);
        self.near.resize_with(n, Neighbourhood::default);
        self.scratch.resize_with(n, AgentScratch::default);
        // A slot new to the batch is all zeros (`resize`) with nothing written; a kept slot
        // keeps its record of what its last build wrote.
        self.written.resize(n, [0; ELEMENTS]);
        // Each observation is cleared by the thread that fills it, just before: what its last
        // build wrote is zeroed, in memory that then stays in that core's cache for the fill.
        self.points
            .par_chunks_mut(POINT_LEN)
            .zip(self.avail.par_chunks_mut(AVAIL_LEN))
            .zip(self.types.par_chunks_mut(ELEMENTS))
            .zip(self.speed_mps.par_iter_mut())
            .zip(self.near.par_iter_mut())
            .zip(self.scratch.par_iter_mut())
            .zip(self.written.par_iter_mut())
            .zip(inputs.par_iter())
            .for_each(|(((((((p, a), t), s), near), scratch), written), input)| {
                for (e, w) in written.iter_mut().enumerate() {
                    let w = std::mem::take(w) as usize;
                    if w > 0 {
                        p[e * POINTS * FEATURES..(e * POINTS + w) * FEATURES].fill(0.0);
                        a[e * POINTS..e * POINTS + w].fill(0);
                    }
                }
                fill(input, near, scratch, p, a, t, s, written)
            });
    }

    /// Hides the ego one frame ago from observation `i` (ChauffeurNet's past-motion dropout: a
    /// network trained so must also read its speed from the scene, not only copy it).
    pub fn drop_ego_history(&mut self, i: usize) {
        for p in 1..EGO_FRAMES {
            let at = i * ELEMENTS * POINTS + p;
            self.avail[at] = 0;
            self.points[at * FEATURES..(at + 1) * FEATURES].fill(0.0);
        }
    }

    /// The point (x, y, yaw) of observation `i`, element `e`, point `p`.
    pub fn point(&self, i: usize, e: usize, p: usize) -> [f32; 3] {
        let at = ((i * ELEMENTS + e) * POINTS + p) * FEATURES;
        [self.points[at], self.points[at + 1], self.points[at + 2]]
    }

    /// Whether point `p` of element `e` of observation `i` is available.
    pub fn available(&self, i: usize, e: usize, p: usize) -> bool {
        self.avail[(i * ELEMENTS + e) * POINTS + p] != 0
    }

    /// The type index of element `e` of observation `i`.
    pub fn element_type(&self, i: usize, e: usize) -> i64 {
        self.types[i * ELEMENTS + e].into()
    }
}

/// The other agents an observation holds, nearest first: track ids and kinds of up to
/// [`AGENTS`] agents seen within [`RADIUS_M`] of `ego` in any of the frames of `agents`.
pub fn select_agents(ego: WorldPose, agents: &[Option<&[AgentState]>]) -> Vec<(u64, AgentKind)> {
    let centre = scenarios::Point::new(ego.x, ego.y);
    let mut seen: Vec<(f64, usize, u64, AgentKind)> = Vec::new();
    for (age, frame) in agents.iter().enumerate() {
        for a in frame.iter().flat_map(|f| f.iter()) {
            let (dx, dy) = (a.centroid.x - centre.x, a.centroid.y - centre.y);
            if dx.abs() >= RADIUS_M || dy.abs() >= RADIUS_M {
                continue;
            }
            let d = a.centroid.distance(centre);
            if d < RADIUS_M {
                seen.push((d, age, a.track_id, a.kind));
            }
        }
    }
    seen.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut out: Vec<(u64, AgentKind)> = Vec::with_capacity(AGENTS);
    for (_, _, id, kind) in seen {
        if out.len() == AGENTS {
            break;
        }
        if !out.iter().any(|(i, _)| *i == id) {
            out.push((id, kind));
        }
    }
    out
}

/// The [`lane_type`] of lane `id` under the frame's `lights`. Only a signalised lane reads its
/// light: the frame's lights are not searched for the others.
fn lane_type_of(map: &Map, lights: &[LaneLight], id: scenarios::LaneId) -> i64 {
    let control = map.lane(id).traffic_control;
    let light =
        if control == TrafficControl::Signal { lights.iter().find(|l| l.lane == id).map(|l| l.state) } else { None };
    lane_type(control, light)
}

/// `hypot(x, y) < RADIUS_M`, with the square root only for points within a micrometre of the
/// circle (where rounding could tell the two forms apart).
fn within_radius(x: f64, y: f64) -> bool {
    const INSIDE2: f64 = (RADIUS_M - 1e-6) * (RADIUS_M - 1e-6);
    const OUTSIDE2: f64 = (RADIUS_M + 1e-6) * (RADIUS_M + 1e-6);
    let d2 = x * x + y * y;
    if d2 < INSIDE2 {
        true
    } else if d2 > OUTSIDE2 {
        false
    } else {
        x.hypot(y) < RADIUS_M
    }
}

/// Writes observation `input` into its slices: every type and the speed, and the points that
/// exist (the caller has zeroed `points` and `avail`). Each element's entry in `written` is
/// raised to one past the last point written (it comes in at 0).
#[allow(clippy::too_many_arguments)]
fn fill(
    input: &ObsInput<'_>,
    near: &mut Neighbourhood,
    scratch: &mut AgentScratch,
    points: &mut [f32],
    avail: &mut [u8],
    types: &mut [u8],
    speed: &mut f32,
    written: &mut [u8; ELEMENTS],
) {
    let ego = input.ego.ego_pose();
    let ego_frame = LocalFrame::of(&ego);
    *speed = input.speed_mps as f32;
    let mut put = |e: usize, p: usize, xyz: [f64; 3]| {
        let at = (e * POINTS + p) * FEATURES;
        for (k, v) in xyz.iter().enumerate() {
            points[at + k] = *v as f32;
        }
        avail[e * POINTS + p] = 1;
        written[e] = written[e].max(p as u8 + 1);
    };
    // The ego: now (the origin of the frame) and the frame before.
    put(0, 0, [0.0, 0.0, 0.0]);
    if let Some(prev) = input.ego_prev {
        let l = ego_frame.pose(scenarios::Point::new(prev.x, prev.y), prev.yaw_rad);
        put(0, 1, [l.x, l.y, l.yaw_rad]);
    }
    types[0] = 0;
    // Other agents over the last frames, newest first. Empty slots are type 1, as l5kit pads.
    types[FIRST_AGENT..FIRST_LANE].fill(1);
    // One pass over each frame's rows, each looked up by its dense track in the chosen ones; the
    // first row of a track in a frame is the one used.
    input.choose_agents(scratch);
    let AgentScratch { nearest: chosen, element, .. } = scratch;
    for (j, &(_, _, _, kind, dense)) in chosen.iter().enumerate() {
        types[FIRST_AGENT + j] = agent_type(kind) as u8;
        if dense as usize >= element.len() {
            element.resize(dense as usize + 1, 0);
        }
        element[dense as usize] = (FIRST_AGENT + j) as u8;
    }
    let mut filled = [[false; AGENT_FRAMES]; FIRST_LANE];
    for (age, (rows, columns)) in input.agents.iter().zip(&input.agent_columns).enumerate() {
        let (Some(rows), Some(c)) = (rows, columns) else { continue };
        for (r, dense) in c.track.iter().enumerate() {
            let e = element.get(*dense as usize).copied().unwrap_or(0) as usize;
            if e != 0 && !filled[e][age] {
                filled[e][age] = true;
                let a = &rows[r];
                let l = ego_frame.pose(a.centroid, a.yaw_rad);
                put(e, age, [l.x, l.y, l.yaw_rad]);
            }
        }
    }
    // Leave `element` all 0 for the next use.
    for &(_, _, _, _, dense) in chosen.iter() {
        element[dense as usize] = 0;
    }
    // Lanes: the centerline at 20 evenly spaced points with the lane's speed limit, typed by its
    // control and light and whether it is on the route. The route's lanes in reach come first
    // (nearest first), then the others; asking for `route.len()` more than are kept leaves none
    // of the route's out.
    types[FIRST_LANE..FIRST_CROSSWALK].fill(5);
    let route = input.route;
    let on_route = |id: scenarios::LaneId| route.contains(&id);
    let lanes = input.map.nearest_lanes_near(
        near,
        scenarios::Point::new(input.ego.x, input.ego.y),
        RADIUS_M,
        LANES + route.len(),
    );
    let ordered = lanes.iter().filter(|l| on_route(l.0)).chain(lanes.iter().filter(|l| !on_route(l.0)));
    let agents_now = input.agents[0].unwrap_or(&[]);
    for (j, &(id, _)) in ordered.take(LANES).enumerate() {
        let e = FIRST_LANE + j;
        let kind = lane_type_of(input.map, input.lights, id);
        let blocked = on_route(id)
            && scenarios::right_of_way::movement_blocked(
                input.map,
                id,
                scenarios::Point::new(input.ego.x, input.ego.y),
                input.ego.yaw_rad,
                agents_now,
                RADIUS_M,
            );
        types[e] = if blocked { BLOCKED_MOVEMENT_TYPE } else { type_index(e, None, (kind, on_route(id))) } as u8;
        let limit = input.map.lane(id).speed_limit_mps.unwrap_or(0.0);
        for (p, q) in input.map.resampled_centerline(id, POINTS).iter().enumerate() {
            let l = ego_frame.point(*q);
            if within_radius(l.x, l.y) {
                put(e, p, [l.x, l.y, limit]);
            }
        }
    }
    // Crosswalks: their vertices.
    types[FIRST_CROSSWALK..ELEMENTS].fill(10);
    let centre = scenarios::Point::new(ego.position.x, ego.position.y);
    let crosswalks = input.map.nearest_crosswalks_near(near, centre, RADIUS_M, CROSSWALKS);
    for (j, &(index, _)) in crosswalks.iter().enumerate() {
        let e = FIRST_CROSSWALK + j;
        for (p, q) in input.map.crosswalks()[index].polygon.iter().take(POINTS).enumerate() {
            let l = ego_frame.point(*q);
            put(e, p, [l.x, l.y, 0.0]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_radius_is_the_hypot_test() {
        let mut rng = scenarios::rng::Rng::new(4);
        for _ in 0..20_000 {
            let a = rng.uniform(-3.2, 3.2);
            // Half on the circle to within a few nanometres, half anywhere.
            let r = if rng.below(2) == 0 { RADIUS_M + rng.uniform(-5e-9, 5e-9) } else { rng.uniform(0.0, 50.0) };
            let (x, y) = (r * a.cos(), r * a.sin());
            assert_eq!(within_radius(x, y), x.hypot(y) < RADIUS_M, "at ({x}, {y})");
        }
    }
}
