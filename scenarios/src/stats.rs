//! Describing a scene set: what `bench scenes stats` prints, and the set's content hash.
//!
//! Every number is computed from the scenes as stored (log and map), never from what a
//! generator meant to make, so the same code describes generated sets, MCAP files and real logs.
//!
//! Event detectors, per scene:
//! - **red-light stop**: at some frame the ego is slower than 0.5 m/s on a signal-controlled lane
//!   whose light is red, within 60 m of the lane's end;
//! - **turn**: the ego drives through junction lanes and its heading changes by more than 45°
//!   between entering and leaving them;
//! - **lane change**: the ego's lane (nearest lane within 2.5 m pointing within 45° of its
//!   heading) moves to a left or right neighbour and stays there for 1 s;
//! - **pedestrian crossing**: a pedestrian within 30 m of the ego stands inside a crosswalk;
//! - **close follower**: for 2 s a vehicle drives behind the ego in its lane within 1.5 s of
//!   headway (see [`follows_closely`]); a slow planner gets rear-ended here;
//! - **log collisions**: frames where the logged ego box overlaps an agent box.

use rayon::prelude::*;
use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::geometry::{wrap_angle, Point};
use crate::map::{LaneId, TrafficControl};
use crate::model::{LightState, Scene};
use crate::set::SceneSet;
use crate::SceneError;

/// The events of one scene (see the module docs for each).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SceneEvents {
    /// The ego stops at a red light.
    pub red_light_stop: bool,
    /// The ego turns at a junction.
    pub turn: bool,
    /// The ego changes lanes.
    pub lane_change: bool,
    /// A pedestrian crosses near the ego.
    pub pedestrian_crossing: bool,
    /// A vehicle follows the ego closely.
    pub close_follower: bool,
    /// Frames where the logged ego overlaps an agent.
    pub log_collisions: usize,
}

/// What one scene contributes to the set's statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneStats {
    /// Scene id.
    pub id: String,
    /// Number of frames.
    pub frames: usize,
    /// Sum over frames of the number of agents.
    pub agents_total: usize,
    /// Sum over frames of the ego speed, m/s.
    pub ego_speed_sum_mps: f64,
    /// |Δspeed| / dt between consecutive frames, m/s².
    pub ego_accel_abs_mps2: Vec<f64>,
    /// Distinct tracks: the agents' and, where the source logs the ego as a track, the ego's.
    pub tracks: usize,
    /// Lanes of the scene's map, and the map's id (maps shared by scenes count once).
    pub map_lanes: (String, usize),
    /// Events in the scene.
    pub events: SceneEvents,
    /// Logged ego frames that its route explains ([`crate::route::coverage`] × frames).
    pub route_frames: f64,
    /// SHA-256 of the scene's JSON serialisation.
    pub hash: [u8; 32],
}

/// Statistics of a whole scene set, as `bench scenes stats --json` prints them.
#[derive(Clone, Debug, Serialize)]
pub struct SetStats {
    /// The set's name (`heldout`, `train`, or the file).
    pub set: String,
    /// Number of scenes.
    pub scenes: usize,
    /// Fewest frames of a scene.
    pub frames_min: usize,
    /// Most frames of a scene.
    pub frames_max: usize,
    /// Mean number of agents per frame.
    pub agents_per_frame_mean: f64,
    /// Agent rows over all frames.
    pub agent_rows: usize,
    /// Distinct tracks (agents, and the ego where the source logs it as a track), summed over scenes.
    pub tracks: usize,
    /// Lanes, summed over distinct maps.
    pub lanes: usize,
    /// Mean ego speed over all frames, m/s.
    pub ego_speed_mps_mean: f64,
    /// 99th percentile of the ego's |acceleration|, m/s².
    pub ego_accel_abs_p99_mps2: f64,
    /// Scenes where the ego stops at a red light.
    pub scenes_with_red_light_stop: usize,
    /// Scenes where the ego turns at a junction.
    pub scenes_with_turn: usize,
    /// Scenes where the ego changes lanes.
    pub scenes_with_lane_change: usize,
    /// Scenes where a pedestrian crosses near the ego.
    pub scenes_with_pedestrian_crossing: usize,
    /// Scenes where a vehicle follows the ego closely.
    pub scenes_with_close_follower: usize,
    /// Frames, over all scenes, where the logged ego overlaps an agent (0 for a sound log).
    pub log_collisions: usize,
    /// Route coverage: the share of logged ego frames within 2 m of a lane of the scene's route
    /// and heading within 30° of it ([`crate::route`]).
    pub route_coverage: f64,
    /// The lowest route coverage of a scene.
    pub route_coverage_min: f64,
    /// SHA-256 over the scene hashes in order: equal sets have equal hashes.
    pub set_hash: String,
}

/// Consecutive frames a follower must stay close for the scene to count as close following.
pub const CLOSE_FOLLOW_FRAMES: usize = 20;

/// Whether a vehicle (`other`, at `other_speed`) drives close behind the ego in its lane: both
/// faster than 3 m/s, the other within 30° of the ego's heading, less than 1.5 m to the side,
/// and its front less than 1.5 s × its speed + 2 m from the ego's rear. A planner that brakes
/// here is hit by the replayed log.
pub fn follows_closely(
    ego: &crate::geometry::OrientedBox,
    ego_speed: f64,
    other: &crate::geometry::OrientedBox,
    other_speed: f64,
) -> bool {
    if ego_speed <= 3.0 || other_speed <= 3.0 || wrap_angle(other.yaw - ego.yaw).abs() > 0.5 {
        return false;
    }
    let fwd = Point::from_heading(ego.yaw);
    let d = other.center - ego.center;
    let lon = d.dot(fwd);
    let gap = -lon - 0.5 * (ego.length + other.length);
    lon < 0.0 && fwd.cross(d).abs() < 1.5 && gap < 1.5 * other_speed + 2.0
}

/// Computes one scene's statistics.
pub fn scene_stats(scene: &Scene) -> SceneStats {
    let dt = scene.dt_s;
    SceneStats {
        id: scene.id.clone(),
        route_frames: crate::route::coverage(scene, scene.route()) * scene.frames.len() as f64,
        frames: scene.frames.len(),
        agents_total: scene.frames.iter().map(|f| f.agents.len()).sum(),
        ego_speed_sum_mps: scene.frames.iter().map(|f| f.ego.speed_mps).sum(),
        ego_accel_abs_mps2: scene
            .frames
            .windows(2)
            .map(|w| ((w[1].ego.speed_mps - w[0].ego.speed_mps) / dt).abs())
            .collect(),
        tracks: scene
            .frames
            .iter()
            .flat_map(|f| f.agents.iter().map(|a| a.track_id))
            .chain(scene.ego_track_id)
            .collect::<std::collections::HashSet<_>>()
            .len(),
        map_lanes: (scene.map.id().to_string(), scene.map.lanes().len()),
        events: scene_events(scene),
        hash: scene_hash(scene),
    }
}

/// Detects the events of one scene from its log and map.
pub fn scene_events(scene: &Scene) -> SceneEvents {
    let map = &scene.map;
    let n = scene.frames.len();
    let lanes: Vec<Option<LaneId>> =
        scene.frames.iter().map(|f| map.aligned_lane(f.ego.position, f.ego.yaw_rad, 2.5)).collect();

    let red_light_stop = scene.frames.iter().zip(&lanes).any(|(f, l)| {
        let Some(l) = l else { return false };
        let lane = map.lane(*l);
        f.ego.speed_mps.abs() < 0.5
            && lane.traffic_control == TrafficControl::Signal
            && f.light_of(*l) == Some(LightState::Red)
            && lane.centerline.last().is_some_and(|end| end.distance(f.ego.position) < 60.0)
    });

    let in_junction: Vec<bool> = lanes.iter().map(|l| l.is_some_and(|l| map.lane(l).in_junction)).collect();
    let mut turn = false;
    let mut k = 0;
    while k < n {
        if in_junction[k] {
            let start = k;
            while k < n && in_junction[k] {
                k += 1;
            }
            let (a, b) = (start.saturating_sub(1), k.min(n - 1));
            if wrap_angle(scene.frames[b].ego.yaw_rad - scene.frames[a].ego.yaw_rad).abs() > std::f64::consts::FRAC_PI_4
            {
                turn = true;
            }
        }
        k += 1;
    }

    let mut lane_change = false;
    let mut settled: Option<LaneId> = None;
    let mut run: (Option<LaneId>, usize) = (None, 0);
    for l in &lanes {
        let l = l.filter(|l| !map.lane(*l).in_junction);
        run = if l == run.0 { (l, run.1 + 1) } else { (l, 1) };
        if let Some(cur) = l {
            if run.1 >= 10 && settled != Some(cur) {
                if let Some(prev) = settled {
                    let p = map.lane(prev);
                    if p.left_neighbours.contains(&cur) || p.right_neighbours.contains(&cur) {
                        lane_change = true;
                    }
                }
                settled = Some(cur);
            }
        }
    }

    let pedestrian_crossing = scene.frames.iter().any(|f| {
        f.agents.iter().any(|a| {
            a.kind == crate::model::AgentKind::Pedestrian
                && a.centroid.distance(f.ego.position) < 30.0
                && map.crosswalk_containing(a.centroid).is_some()
        })
    });

    let mut close_run = 0;
    let mut close_follower = false;
    for (k, f) in scene.frames.iter().enumerate() {
        let ego = scene.ego_footprint(k);
        let close = f
            .agents
            .iter()
            .any(|a| a.kind.is_vehicle() && follows_closely(&ego, f.ego.speed_mps, &a.footprint(), a.speed_mps()));
        close_run = if close { close_run + 1 } else { 0 };
        close_follower |= close_run >= CLOSE_FOLLOW_FRAMES;
    }

    let log_collisions = (0..n)
        .filter(|&i| {
            let ego = scene.ego_footprint(i);
            scene.frames[i].agents.iter().any(|a| ego.overlaps(&a.footprint()))
        })
        .count();

    SceneEvents { red_light_stop, turn, lane_change, pedestrian_crossing, close_follower, log_collisions }
}

/// SHA-256 of a scene's JSON serialisation (map included), streamed into the hasher.
pub fn scene_hash(scene: &Scene) -> [u8; 32] {
    struct HashWriter(Sha256);
    impl std::io::Write for HashWriter {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.update(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut w = std::io::BufWriter::with_capacity(1 << 16, HashWriter(Sha256::new()));
    serde_json::to_writer(&mut w, scene).expect("scenes serialise to JSON");
    let w = w.into_inner().unwrap_or_else(|_| unreachable!("hashing never fails"));
    w.0.finalize().into()
}

/// The set hash of scenes with these scene hashes, in order: SHA-256 over the count and the
/// scene hashes, as hex.
pub fn fold_hashes(hashes: &[[u8; 32]]) -> String {
    let mut h = Sha256::new();
    h.update((hashes.len() as u64).to_le_bytes());
    for x in hashes {
        h.update(x);
    }
    crate::digest::hex(&h.finalize())
}

/// The set hash of `scenes` (equal to `set_hash` of [`set_stats`] on the same scenes).
pub fn set_hash(scenes: &[Scene]) -> String {
    fold_hashes(&scene_hashes(scenes))
}

/// The scene hash of each of `scenes`, in order (computed in parallel): a set streamed block by
/// block folds these with [`fold_hashes`] into its [`set_hash`].
pub fn scene_hashes(scenes: &[Scene]) -> Vec<[u8; 32]> {
    scenes.par_iter().map(scene_hash).collect()
}

/// Folds per-scene statistics (in set order) into the set's statistics.
pub fn summarise(set: String, scenes: &[SceneStats]) -> SetStats {
    let frames: usize = scenes.iter().map(|s| s.frames).sum();
    let mut accels: Vec<f64> = scenes.iter().flat_map(|s| s.ego_accel_abs_mps2.iter().copied()).collect();
    accels.sort_by(f64::total_cmp);
    let p99 = if accels.is_empty() { 0.0 } else { accels[((accels.len() - 1) as f64 * 0.99).round() as usize] };
    let hashes: Vec<[u8; 32]> = scenes.iter().map(|s| s.hash).collect();
    let count = |f: fn(&SceneStats) -> bool| scenes.iter().filter(|s| f(s)).count();
    let per_frame = |x: f64| if frames == 0 { 0.0 } else { x / frames as f64 };
    SetStats {
        set,
        scenes: scenes.len(),
        frames_min: scenes.iter().map(|s| s.frames).min().unwrap_or(0),
        frames_max: scenes.iter().map(|s| s.frames).max().unwrap_or(0),
        agents_per_frame_mean: per_frame(scenes.iter().map(|s| s.agents_total as f64).sum()),
        agent_rows: scenes.iter().map(|s| s.agents_total).sum(),
        tracks: scenes.iter().map(|s| s.tracks).sum(),
        lanes: scenes.iter().map(|s| s.map_lanes.clone()).collect::<std::collections::BTreeMap<_, _>>().values().sum(),
        ego_speed_mps_mean: per_frame(scenes.iter().map(|s| s.ego_speed_sum_mps).sum()),
        ego_accel_abs_p99_mps2: p99,
        scenes_with_red_light_stop: count(|s| s.events.red_light_stop),
        scenes_with_turn: count(|s| s.events.turn),
        scenes_with_lane_change: count(|s| s.events.lane_change),
        scenes_with_pedestrian_crossing: count(|s| s.events.pedestrian_crossing),
        scenes_with_close_follower: count(|s| s.events.close_follower),
        log_collisions: scenes.iter().map(|s| s.events.log_collisions).sum(),
        route_coverage: if frames == 0 { 1.0 } else { per_frame(scenes.iter().map(|s| s.route_frames).sum()) },
        route_coverage_min: scenes
            .iter()
            .map(|s| if s.frames == 0 { 1.0 } else { s.route_frames / s.frames as f64 })
            .fold(1.0, f64::min),
        set_hash: fold_hashes(&hashes),
    }
}

/// Streams a whole set through [`scene_stats`] (in parallel, in order) and summarises it.
/// `progress` is called with the number of scenes done so far.
pub fn set_stats(set: &SceneSet, mut progress: impl FnMut(usize)) -> Result<SetStats, SceneError> {
    let mut all = Vec::new();
    set.for_each_block(|_, scenes| {
        let stats: Vec<SceneStats> = scenes.par_iter().map(scene_stats).collect();
        all.extend(stats);
        progress(all.len());
        Ok(())
    })?;
    Ok(summarise(set.name(), &all))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{test_lane, Map, MapData};
    use crate::model::{AgentKind, AgentState, EgoState, Extent, Frame, LaneLight};

    /// A straight signalised approach (lane 0) along x; the ego drives it at `speeds`.
    fn scene(speeds: &[f64], light: LightState, follower_gap: Option<f64>) -> Scene {
        let map = Map::new(MapData {
            id: "t".into(),
            lanes: vec![test_lane(
                0,
                vec![Point::new(0.0, 0.0), Point::new(100.0, 0.0)],
                TrafficControl::Signal,
                false,
            )],
            crosswalks: vec![],
            stop_lines: vec![],
            ..Default::default()
        });
        let mut x = 60.0;
        let frames = speeds
            .iter()
            .enumerate()
            .map(|(k, &v)| {
                x += v * 0.1;
                let agents = follower_gap
                    .map(|g| AgentState {
                        track_id: 7,
                        kind: AgentKind::Car,
                        centroid: Point::new(x - 4.87 - g, 0.2),
                        yaw_rad: 0.0,
                        extent: Extent { length_m: 4.87, width_m: 1.85 },
                        velocity_mps: Point::new(v, 0.0),
                    })
                    .into_iter()
                    .collect();
                Frame {
                    timestamp_s: k as f64 * 0.1,
                    ego: EgoState { position: Point::new(x, 0.0), yaw_rad: 0.0, speed_mps: v },
                    agents,
                    traffic_lights: vec![LaneLight { lane: LaneId(0), state: light }],
                }
            })
            .collect();
        Scene::hand_built("t", 0.1, Some(map), frames)
    }

    #[test]
    fn red_light_stop_needs_a_red_light_and_a_stop() {
        let stop: Vec<f64> = (0..40).map(|k| if k < 20 { 5.0 - 0.25 * k as f64 } else { 0.0 }).collect();
        assert!(scene_events(&scene(&stop, LightState::Red, None)).red_light_stop);
        assert!(!scene_events(&scene(&stop, LightState::Green, None)).red_light_stop);
        assert!(!scene_events(&scene(&[6.0; 40], LightState::Red, None)).red_light_stop);
    }

    #[test]
    fn close_following_and_collisions_are_detected() {
        let ev = scene_events(&scene(&[8.0; 30], LightState::Green, Some(4.0)));
        assert!(ev.close_follower && ev.log_collisions == 0);
        let ev = scene_events(&scene(&[8.0; 30], LightState::Green, Some(30.0)));
        assert!(!ev.close_follower);
        let ev = scene_events(&scene(&[8.0; 15], LightState::Green, Some(4.0)));
        assert!(!ev.close_follower, "too short to count");
        let ev = scene_events(&scene(&[8.0; 30], LightState::Green, Some(-1.0)));
        assert_eq!(ev.log_collisions, 30);
    }

    #[test]
    fn p99_and_hash_summarise_in_order() {
        let a = scene_stats(&scene(&[8.0; 30], LightState::Green, None));
        let mut b = scene_stats(&scene(&[4.0; 30], LightState::Red, None));
        b.ego_accel_abs_mps2[3] = 10.0;
        let ab = summarise("x".into(), &[a.clone(), b.clone()]);
        let ba = summarise("x".into(), &[b, a]);
        assert_ne!(ab.set_hash, ba.set_hash, "order is part of the set");
        assert_eq!(ab.scenes, 2);
        assert!((ab.ego_speed_mps_mean - 6.0).abs() < 1e-9);
        assert!(ab.ego_accel_abs_p99_mps2 < 10.0, "one outlier in 58 is above the 99th percentile");
    }
}
