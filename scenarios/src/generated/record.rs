//! Records simulated traffic as a scene and chooses which driver is the ego.

use std::sync::Arc;

use crate::geometry::Point;
use crate::map::{LaneId, Map, TrafficControl};
use crate::model::{AgentKind, AgentState, EgoState, Extent, Frame, LaneLight, Scene, SceneOrigin};
use crate::rng::{mix_seed, Rng};
use crate::stats::scene_events;
use crate::SceneError;

use super::network::{self, Network};
use super::traffic::{Traffic, DT};
use super::{Split, FRAMES_PER_SCENE, GENERATOR_VERSION, PERCEPTION_RADIUS_M};

/// Warm-up before recording starts, s: queues form and arrivals reach the whole map.
const WARMUP_S: f64 = 40.0;
/// Hardest acceleration or braking the ego's log may contain, m/s².
const EGO_ACCEL_LIMIT_MPS2: f64 = 4.0;
/// Least distance the ego drives in a scene, m: an ego that waits the whole scene tests nothing.
const EGO_MIN_TRAVEL_M: f64 = 60.0;
/// Most candidate drivers judged as ego per traffic run.
const MAX_EGO_TRIALS: usize = 16;
/// Tries with fresh traffic seeds before giving up on a scene.
const MAX_ATTEMPTS: u64 = 8;

/// How a scene was made.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerationReport {
    /// Traffic seeds tried (1 when the first traffic run gave a valid ego).
    pub attempts: u64,
    /// Track id of the simulated driver chosen as ego.
    pub ego_track: u64,
    /// What the scene was chosen to show (`red_light_stop`, `turn`, …), met or not.
    pub wanted: &'static str,
    /// Whether the chosen ego shows it.
    pub wanted_met: bool,
    /// Frames × pairs of recorded agents (not the ego) whose boxes overlap.
    pub agent_overlaps: usize,
}

#[derive(Clone, Copy)]
struct Snap {
    id: u64,
    kind: AgentKind,
    extent: Extent,
    pos: Point,
    yaw: f64,
    speed: f64,
}

struct Candidate {
    id: u64,
    extent: Extent,
    red_stop: bool,
    turned: bool,
    lane_changes: u32,
}

/// Kinds of scene the held-out set must contain, in the order scene indices cycle through.
const WANTED: [&str; 5] = ["red_light_stop", "turn", "pedestrian_crossing", "lane_change", "close_follower"];

fn quantise(x: f64, step: f64) -> f64 {
    (x / step).round() * step
}

pub(crate) fn generate_scene(split: Split, index: u64) -> Result<Scene, SceneError> {
    generate_scene_with_report(split, index).map(|(s, _)| s)
}

pub(crate) fn generate_scene_with_report(split: Split, index: u64) -> Result<(Scene, GenerationReport), SceneError> {
    let map_seed = split.map_seed(index);
    let mut map_rng = Rng::new(mix_seed(&[GENERATOR_VERSION as u64, 1, map_seed]));
    let net = network::build(&mut map_rng);
    let id = format!("gen{GENERATOR_VERSION}-{}-{index:05}", split.name());
    let map = Arc::new(Map::new(net.map_data(format!("gen{GENERATOR_VERSION}-map-{map_seed}"))));
    let wanted = WANTED[(index % WANTED.len() as u64) as usize];
    for attempt in 0..MAX_ATTEMPTS {
        let mut rng = Rng::new(mix_seed(&[GENERATOR_VERSION as u64, 2, map_seed, attempt]));
        if let Some((frames, extent, report)) = run_and_record(&net, &map, &mut rng, wanted) {
            let scene = Scene {
                id,
                origin: SceneOrigin::Generated { version: GENERATOR_VERSION, split: split.name().into(), index },
                dt_s: DT,
                ego_extent: extent,
                ego_track_id: None,
                map,
                frames,
                columns: Default::default(),
                route: Default::default(),
                paths: Default::default(),
            };
            return Ok((scene, GenerationReport { attempts: attempt + 1, ..report }));
        }
    }
    Err(SceneError::Generation { split: split.name().into(), index, reason: "no driver made a valid ego log".into() })
}

fn run_and_record(
    net: &Network,
    map: &Arc<Map>,
    rng: &mut Rng,
    wanted: &'static str,
) -> Option<(Vec<Frame>, Extent, GenerationReport)> {
    let mut traffic = Traffic::new(net, rng);
    let warmup_steps = (WARMUP_S / DT).round() as usize;
    for _ in 0..warmup_steps {
        traffic.step();
    }
    for v in &mut traffic.vehicles {
        v.red_stop = false;
        v.turned = false;
        v.lane_changes = 0;
    }
    let parked: Vec<Snap> = net
        .parking
        .iter()
        .map(|p| {
            let (kind, extent) = if rng.chance(0.9) {
                (
                    AgentKind::Car,
                    Extent {
                        length_m: rng.normal_clamped(4.6, 0.3, 3.9, 5.3),
                        width_m: rng.normal_clamped(1.85, 0.08, 1.65, 2.0),
                    },
                )
            } else {
                (AgentKind::Truck, Extent { length_m: rng.uniform(5.8, 6.4), width_m: 2.1 })
            };
            Snap { id: traffic.new_id(), kind, extent, pos: p.pos, yaw: p.yaw, speed: 0.0 }
        })
        .collect();
    let at_start: Vec<u64> = traffic.vehicles.iter().filter(|v| v.kind == AgentKind::Car).map(|v| v.id).collect();
    let mut frames: Vec<Vec<Snap>> = Vec::with_capacity(FRAMES_PER_SCENE);
    let mut lights: Vec<Vec<LaneLight>> = Vec::with_capacity(FRAMES_PER_SCENE);
    let signal_lanes: Vec<u32> =
        (0..net.lanes.len() as u32).filter(|l| net.lanes[*l as usize].control == TrafficControl::Signal).collect();
    for k in 0..FRAMES_PER_SCENE {
        if k > 0 {
            traffic.step();
        }
        let mut snaps: Vec<Snap> = Vec::with_capacity(traffic.vehicles.len() + traffic.peds.len() + parked.len());
        snaps.extend(traffic.vehicles.iter().map(|v| Snap {
            id: v.id,
            kind: v.kind,
            extent: v.extent,
            pos: v.pos,
            yaw: v.yaw,
            speed: v.v,
        }));
        snaps.extend(traffic.peds.iter().map(|p| Snap {
            id: p.id,
            kind: AgentKind::Pedestrian,
            extent: p.extent,
            pos: p.pos,
            yaw: p.yaw,
            speed: if p.moving { p.speed_mps() } else { 0.0 },
        }));
        snaps.extend(parked.iter().copied());
        for s in &mut snaps {
            s.pos = Point::new(quantise(s.pos.x, 1e-3), quantise(s.pos.y, 1e-3));
            s.yaw = quantise(s.yaw, 1e-5);
            s.speed = quantise(s.speed, 1e-3);
        }
        snaps.sort_by_key(|s| s.id);
        frames.push(snaps);
        lights.push(
            signal_lanes
                .iter()
                .map(|&l| LaneLight { lane: LaneId(l), state: net.light(l, traffic.t).unwrap() })
                .collect(),
        );
    }
    let last: std::collections::HashSet<u64> = frames[FRAMES_PER_SCENE - 1].iter().map(|s| s.id).collect();
    let mut candidates: Vec<Candidate> = traffic
        .vehicles
        .iter()
        .filter(|v| at_start.contains(&v.id) && last.contains(&v.id))
        .map(|v| Candidate {
            id: v.id,
            extent: v.extent,
            red_stop: v.red_stop,
            turned: v.turned,
            lane_changes: v.lane_changes,
        })
        .collect();
    // A deterministic shuffle, so the ego is not always the oldest car.
    for i in (1..candidates.len()).rev() {
        let j = rng.below(i + 1);
        candidates.swap(i, j);
    }
    let series = |id: u64| -> Vec<Snap> { frames.iter().map(|f| *f.iter().find(|s| s.id == id).unwrap()).collect() };
    // Candidates whose simulated history suggests the wanted event are tried first; each is
    // judged by the same detectors `bench scenes stats` uses, on the scene it would make.
    let hint = |c: &Candidate| match wanted {
        "red_light_stop" => c.red_stop,
        "turn" => c.turned,
        "lane_change" => c.lane_changes > 0,
        _ => true,
    };
    candidates.sort_by_key(|c| !hint(c));
    let mut fallback: Option<(Vec<Frame>, Extent, u64)> = None;
    let mut chosen: Option<(Vec<Frame>, Extent, u64)> = None;
    for c in candidates.iter().take(MAX_EGO_TRIALS) {
        let ego = series(c.id);
        if !ego_motion_is_valid(&ego) {
            continue;
        }
        let scene = Scene {
            id: String::new(),
            origin: SceneOrigin::Log { dataset: String::new(), file: String::new() },
            dt_s: DT,
            ego_extent: c.extent,
            ego_track_id: None,
            map: map.clone(),
            frames: scene_frames(&frames, &lights, &ego, c.id),
            columns: Default::default(),
            route: Default::default(),
            paths: Default::default(),
        };
        let ev = scene_events(&scene);
        if ev.log_collisions > 0 {
            continue;
        }
        let met = match wanted {
            "red_light_stop" => ev.red_light_stop,
            "turn" => ev.turn,
            "lane_change" => ev.lane_change,
            "pedestrian_crossing" => ev.pedestrian_crossing,
            _ => ev.close_follower,
        };
        if met {
            chosen = Some((scene.frames, c.extent, c.id));
            break;
        }
        if fallback.is_none() {
            fallback = Some((scene.frames, c.extent, c.id));
        }
    }
    let met = chosen.is_some();
    let (out, extent, ego_id) = chosen.or(fallback)?;
    let mut overlaps = 0;
    for f in &out {
        let agents = &f.agents;
        for i in 0..agents.len() {
            for j in i + 1..agents.len() {
                if agents[i].kind != AgentKind::Pedestrian || agents[j].kind != AgentKind::Pedestrian {
                    overlaps += agents[i].footprint().overlaps(&agents[j].footprint()) as usize;
                }
            }
        }
    }
    Some((
        out,
        extent,
        GenerationReport { attempts: 0, ego_track: ego_id, wanted, wanted_met: met, agent_overlaps: overlaps },
    ))
}

/// The frames of the scene in which `ego_id` is the ego.
fn scene_frames(frames: &[Vec<Snap>], lights: &[Vec<LaneLight>], ego: &[Snap], ego_id: u64) -> Vec<Frame> {
    frames
        .iter()
        .enumerate()
        .map(|(k, snaps)| {
            let e = ego[k];
            let agents: Vec<AgentState> = snaps
                .iter()
                .filter(|s| s.id != ego_id && (s.pos - e.pos).norm2() <= PERCEPTION_RADIUS_M * PERCEPTION_RADIUS_M)
                .map(|s| AgentState {
                    track_id: s.id,
                    kind: s.kind,
                    centroid: s.pos,
                    yaw_rad: s.yaw,
                    extent: s.extent,
                    velocity_mps: Point::new(
                        quantise(s.speed * s.yaw.cos(), 1e-3),
                        quantise(s.speed * s.yaw.sin(), 1e-3),
                    ),
                })
                .collect();
            Frame {
                timestamp_s: quantise(k as f64 * DT, 1e-6),
                ego: EgoState { position: e.pos, yaw_rad: e.yaw, speed_mps: e.speed },
                agents,
                traffic_lights: lights[k].clone(),
            }
        })
        .collect()
}

/// The ego drives far enough, and never accelerates or brakes harder than the limit.
fn ego_motion_is_valid(ego: &[Snap]) -> bool {
    let accel_ok = ego.windows(2).all(|w| ((w[1].speed - w[0].speed) / DT).abs() <= EGO_ACCEL_LIMIT_MPS2);
    let travelled: f64 = ego.windows(2).map(|w| w[0].pos.distance(w[1].pos)).sum();
    accel_ok && travelled >= EGO_MIN_TRAVEL_M
}
