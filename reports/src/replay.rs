//! Playback of the worst (planner, seed, scene) units of a run: which units, and what was
//! simulated in them; written as a Rerun recording per unit, all in one `.rrd` file
//! (`rerun_rrd`, feature `replay`), and as MCAP for Foxglove ([`crate::foxglove`]).
//!
//! **Ranking** (worst first): failure events of the scene — D2R(≥4 m) plus one per collision
//! type seen, plus one when the planner failed on it — then colliding frames, then the largest
//! distance to the logged path; ties go by the run's planner order, then seed, then scene index.
//! A unit with the same planner, scene and numbers as one already listed (another seed of a
//! deterministic planner) is skipped, so the K units are K different outcomes.
//!
//! **What a recording holds**, on the `time` timeline (seconds from the scene start; 10 Hz for
//! the generated world and the real logs) and the `frame` timeline, in metres relative to the
//! scene's first logged ego position (so f32 keeps millimetres on real logs' world coordinates):
//! - `map/lanes`, `map/crosswalks`, `map/stop_lines` (static);
//! - `log/ego_path`: the logged ego path (static); `log/ego`: the logged ego box per frame;
//! - `sim/ego`: the simulated ego box; `sim/trail`: its path so far;
//! - `agents`: every agent box of the frame, coloured by kind (car, bus, truck, cyclist,
//!   pedestrian, other), where the run simulated them (`--agents reactive`), with the logged
//!   boxes faint beside them in `log/agents`;
//! - `lights`: the last 8 m of each controlled lane, coloured by the light's state;
//! - `events/collision`: a text entry (type, track id, nuPlan's class and whether the ego was at
//!   fault) and a marker at each colliding frame;
//! - `plots/speed_mps`, `plots/accel_mps2`, `plots/d2r_m`: the simulated ego's time series.

use std::collections::HashMap;
use std::path::Path;

use harness::agents::{AgentMode, ReactiveIdm, SimulatedAgents};
use harness::kinematics::EgoPose;
use polars::prelude::*;
use scenarios::generated::Split;
use scenarios::{AgentKind, AgentState, LightState, Point, Scene, SceneSet};

use crate::ReportError;

/// One unit to replay: where it ranks, what it is, and its simulated frames.
#[derive(Clone, Debug)]
pub struct WorstUnit {
    /// Rank, 1 = worst.
    pub rank: usize,
    /// Planner name.
    pub planner: String,
    /// Seed.
    pub seed: u64,
    /// Index of the scene in the run's set.
    pub scene_index: usize,
    /// Scene id.
    pub scene_id: String,
    /// Failure events (see the module doc).
    pub failure_events: usize,
    /// Colliding frames.
    pub collision_frames: usize,
    /// Largest distance to the logged path, m.
    pub d2r_max_m: f64,
}

impl WorstUnit {
    /// A name for the unit: `01-idm-seed0-scene0042`.
    pub fn name(&self) -> String {
        let safe = harness::results::file_key(&self.planner);
        format!("{:02}-{safe}-seed{}-scene{:04}", self.rank, self.seed, self.scene_index)
    }
}

/// The simulated frames of one unit scene, from its frames file.
#[derive(Clone, Debug, Default)]
pub struct SimFrames {
    /// Simulated ego position per frame, m.
    pub position: Vec<Point>,
    /// Simulated ego heading, rad.
    pub yaw_rad: Vec<f64>,
    /// Speed, m/s.
    pub speed_mps: Vec<f64>,
    /// Acceleration, m/s².
    pub accel_mps2: Vec<f64>,
    /// Distance to the logged path, m.
    pub d2r_m: Vec<f64>,
    /// Collision type (`front`, `rear`, `side`) and the agent's track id, where there is one.
    pub collision: Vec<Option<(String, u64)>>,
    /// nuPlan's class of the collision (`stopped_ego`, …) and whether the ego was at fault.
    pub fault: Vec<Option<(String, bool)>>,
    /// The agents of each simulated frame where the run's agents reacted (`--agents reactive`),
    /// rebuilt from the scene and the simulated ego ([`with_simulated_agents`]); `None` where
    /// they replayed the log.
    pub agents: Option<Vec<Vec<AgentState>>>,
}

impl SimFrames {
    /// The simulated ego poses (position and heading; the speed from the positions).
    pub fn poses(&self) -> Vec<EgoPose> {
        (0..self.position.len())
            .map(|i| EgoPose { position: self.position[i], yaw_rad: self.yaw_rad[i], speed_mps: self.speed_mps[i] })
            .collect()
    }

    /// The frame's collision as a line of the event log: type, track, nuPlan's class and fault.
    pub fn event(&self, i: usize, dt_s: f64) -> Option<String> {
        let (kind, track) = self.collision.get(i)?.as_ref()?;
        let fault = match self.fault.get(i).and_then(Option::as_ref) {
            Some((class, true)) => format!(" ({class}, at fault)"),
            Some((class, false)) => format!(" ({class}, not at fault)"),
            None => String::new(),
        };
        Some(format!("{kind} collision with track {track}{fault} at {:.1} s", i as f64 * dt_s))
    }
}

/// The other agents of the run in `dir` (its manifest's `simulator.agents`; a run written before
/// it was recorded replayed the log).
pub fn run_agent_mode(dir: &Path) -> Result<AgentMode, ReportError> {
    let manifest = harness::experiment::read_manifest(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    Ok(manifest.simulator.agents)
}

/// Fills `sim.agents` where the run's agents reacted (`mode`): they are a function of the scene
/// and the simulated ego's positions ([`harness::agents::SimulatedAgents::replay`]), so the
/// playback shows them where the run simulated them.
pub fn with_simulated_agents(mode: AgentMode, scene: &Scene, sim: &mut SimFrames) {
    if mode == AgentMode::Reactive {
        let agents = SimulatedAgents::replay(scene, &sim.poses(), ReactiveIdm::DEFAULT);
        sim.agents = Some((0..=agents.now()).map(|t| agents.frame(t).to_vec()).collect());
    }
}

fn invalid(path: &Path) -> impl Fn(PolarsError) -> ReportError + '_ {
    move |e| ReportError::Invalid { path: path.to_path_buf(), what: e.to_string() }
}

/// The `k` worst units of the finished run in `dir`.
pub fn worst_units(dir: &Path, k: usize) -> Result<Vec<WorstUnit>, ReportError> {
    let manifest = harness::experiment::read_manifest(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    let (planners, seeds) = (&manifest.planners, &manifest.seeds);
    let sums = harness::experiment::Checksums::of(&manifest);
    let mut all = Vec::new();
    for (p_order, planner) in planners.iter().enumerate() {
        for &seed in seeds {
            let (path, _) = harness::experiment::results_files(dir, &manifest, planner, seed);
            sums.verify(dir, &path).map_err(|e| ReportError::Run(e.to_string()))?;
            let rows = harness::results::read_scenes(&path).map_err(|e| ReportError::Run(e.to_string()))?;
            for r in rows {
                let m = &r.metrics;
                let unit = WorstUnit {
                    rank: 0,
                    planner: planner.clone(),
                    seed,
                    scene_index: r.scene_index,
                    scene_id: r.scene_id.clone(),
                    failure_events: m.failure() + r.error.is_some() as usize,
                    collision_frames: m.cl_frames(),
                    d2r_max_m: m.d2r_max_m,
                };
                all.push((p_order, unit));
            }
        }
    }
    all.sort_by(|(pa, a), (pb, b)| {
        b.failure_events
            .cmp(&a.failure_events)
            .then(b.collision_frames.cmp(&a.collision_frames))
            .then(b.d2r_max_m.total_cmp(&a.d2r_max_m))
            .then(pa.cmp(pb))
            .then(a.seed.cmp(&b.seed))
            .then(a.scene_index.cmp(&b.scene_index))
    });
    // A seed that reproduces a unit already listed (same planner, scene and numbers, as every
    // seed of a deterministic planner does) would only repeat it.
    let mut seen = std::collections::HashSet::new();
    Ok(all
        .into_iter()
        .filter(|(_, u)| {
            seen.insert((u.planner.clone(), u.scene_index, u.failure_events, u.collision_frames, u.d2r_max_m.to_bits()))
        })
        .take(k)
        .enumerate()
        .map(|(i, (_, mut u))| {
            u.rank = i + 1;
            u
        })
        .collect())
}

/// Reads the simulated frames of `scene_index` from the unit's frames file.
pub fn sim_frames(dir: &Path, planner: &str, seed: u64, scene_index: usize) -> Result<SimFrames, ReportError> {
    let manifest = harness::experiment::read_manifest(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    let (_, path) = harness::experiment::results_files(dir, &manifest, planner, seed);
    harness::experiment::Checksums::of(&manifest).verify(dir, &path).map_err(|e| ReportError::Run(e.to_string()))?;
    let df = harness::results::read_parquet(&path)
        .map_err(|e| ReportError::Run(e.to_string()))?
        .lazy()
        .filter(col("scene_index").eq(lit(scene_index as u64)))
        .sort(["frame"], SortMultipleOptions::default())
        .collect()
        .map_err(invalid(&path))?;
    let f64s = |name: &str| -> Result<Vec<f64>, ReportError> {
        let ca = df.column(name).map_err(invalid(&path))?.f64().map_err(invalid(&path))?.clone();
        Ok((0..ca.len()).map(|i| ca.get(i).unwrap_or(f64::NAN)).collect())
    };
    let (x, y) = (f64s("x_m")?, f64s("y_m")?);
    let kinds = df.column("collision").map_err(invalid(&path))?.str().map_err(invalid(&path))?.clone();
    let tracks = df.column("collision_track_id").map_err(invalid(&path))?.u64().map_err(invalid(&path))?.clone();
    let classes = df.column("collision_class").map_err(invalid(&path))?.str().map_err(invalid(&path))?.clone();
    let at_fault = df.column("at_fault").map_err(invalid(&path))?.bool().map_err(invalid(&path))?.clone();
    Ok(SimFrames {
        position: x.iter().zip(&y).map(|(x, y)| Point::new(*x, *y)).collect(),
        yaw_rad: f64s("yaw_rad")?,
        speed_mps: f64s("speed_mps")?,
        accel_mps2: f64s("accel_mps2")?,
        d2r_m: f64s("d2r_m")?,
        collision: (0..df.height())
            .map(|i| kinds.get(i).map(|k| (k.to_string(), tracks.get(i).unwrap_or_default())))
            .collect(),
        fault: (0..df.height())
            .map(|i| classes.get(i).map(|c| (c.to_string(), at_fault.get(i).unwrap_or(false))))
            .collect(),
        agents: None,
    })
}

/// The scene set a run was made on, from its manifest (`scenes.set`, `scenes.count`).
pub fn run_scene_set(dir: &Path) -> Result<SceneSet, ReportError> {
    let manifest = harness::experiment::read_manifest(dir).map_err(|e| ReportError::Run(e.to_string()))?;
    let (name, count) = (&manifest.scenes.set, manifest.scenes.count);
    Ok(match name.parse::<Split>() {
        Ok(split) => SceneSet::generated(split, Some(count)),
        Err(_) => SceneSet::from_source(name),
    })
}

/// Loads the scene of each unit (each scene once), checking it is the one the run saw.
pub fn scenes_of(dir: &Path, units: &[WorstUnit]) -> Result<HashMap<usize, Scene>, ReportError> {
    let set = run_scene_set(dir)?;
    let mut out = HashMap::new();
    for u in units {
        if out.contains_key(&u.scene_index) {
            continue;
        }
        let scene = set.scene(u.scene_index).map_err(|e| ReportError::Run(e.to_string()))?;
        if scene.id != u.scene_id {
            return Err(ReportError::Run(format!(
                "scene {} of {} is `{}`, but the run recorded `{}`: the scene set changed since the run",
                u.scene_index,
                set.name(),
                scene.id,
                u.scene_id
            )));
        }
        out.insert(u.scene_index, scene);
    }
    Ok(out)
}

/// RGB of an agent kind.
pub fn kind_colour(kind: AgentKind) -> [u8; 3] {
    match kind {
        AgentKind::Car => [66, 133, 244],
        AgentKind::Bus => [171, 71, 188],
        AgentKind::Truck => [121, 85, 72],
        AgentKind::Cyclist => [0, 172, 193],
        AgentKind::Pedestrian => [67, 160, 71],
        AgentKind::Other => [158, 158, 158],
    }
}

/// RGB of a light state.
pub fn light_colour(state: LightState) -> [u8; 3] {
    match state {
        LightState::Red => [229, 57, 53],
        LightState::Yellow => [253, 216, 53],
        LightState::Green => [67, 160, 71],
        LightState::Unknown => [189, 189, 189],
    }
}

/// The corners of a box, closed (first corner repeated), relative to `origin`.
pub fn box_outline(center: Point, yaw: f64, length: f64, width: f64, origin: Point) -> Vec<[f32; 2]> {
    let b = scenarios::OrientedBox { center, yaw, length, width };
    let mut pts: Vec<[f32; 2]> = b.corners().iter().map(|c| rel(*c, origin)).collect();
    pts.push(pts[0]);
    pts
}

/// `p` relative to `origin`, as f32.
pub fn rel(p: Point, origin: Point) -> [f32; 2] {
    [(p.x - origin.x) as f32, (p.y - origin.y) as f32]
}

/// The last `len` metres of a polyline.
pub fn tail(points: &[Point], len: f64) -> Vec<Point> {
    let mut out = vec![];
    let mut acc = 0.0;
    for w in points.windows(2).rev() {
        if out.is_empty() {
            out.push(w[1]);
        }
        out.push(w[0]);
        acc += w[0].distance(w[1]);
        if acc >= len {
            break;
        }
    }
    out.reverse();
    out
}
