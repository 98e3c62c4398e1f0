//! The worst units as MCAP for Foxglove: JSON messages under Foxglove's well-known schema names,
//! so its 3D, Plot and Log panels show them without configuration.
//!
//! Unit k (rank k, `01-idm-seed0-scene0042`) owns the topics `/worst/{name}/…` and the log-time
//! slot [k·100 s, (k+1)·100 s), so playing the file shows the units one after another:
//! - `/worst/{name}/scene` — `foxglove.SceneUpdate` in frame `world` (metres from the scene's first
//!   logged ego position): entity `map` (lane centerlines, crosswalks, stop lines; once, lifetime 0
//!   = forever), then per frame the entities `agents` (a cube per agent, coloured by kind, 1.5 m
//!   tall), `log_ego` (grey), `sim_ego` (orange) and `lights` (the last 8 m of each controlled
//!   lane, coloured by state), each replacing the one of the frame before;
//! - `/worst/{name}/ego` — `bench.EgoSample`: `{time_s, frame, speed_mps, accel_mps2, d2r_m,
//!   collision}` per frame, for the Plot panel;
//! - `/worst/{name}/events` — `foxglove.Log`: one warning per colliding frame;
//! - metadata record `bench.unit` per unit: planner, seed, scene, rank and the ranking numbers.
//!
//! The JSON schemas written into the file (below) describe exactly the fields written.

use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::Path;

use scenarios::{Point, Scene};
use serde_json::{json, Value};

use crate::replay::{kind_colour, light_colour, rel, tail, SimFrames, WorstUnit};
use crate::ReportError;

/// Log-time slot of one unit, ns.
const SLOT_NS: u64 = 100_000_000_000;

const SCENE_UPDATE_SCHEMA: &str = r##"{"title":"foxglove.SceneUpdate","type":"object",
"description":"Entities to draw in Foxglove's 3D panel (the subset of fields bench writes)",
"properties":{"deletions":{"type":"array"},"entities":{"type":"array","items":{"type":"object","properties":{
"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},
"frame_id":{"type":"string"},"id":{"type":"string"},
"lifetime":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}},"description":"0 = forever"},
"frame_locked":{"type":"boolean"},"metadata":{"type":"array"},
"cubes":{"type":"array","items":{"type":"object","properties":{
 "pose":{"type":"object","properties":{"position":{"type":"object"},"orientation":{"type":"object"}}},
 "size":{"type":"object","description":"x length, y width, z height, m"},
 "color":{"type":"object","description":"r, g, b, a in [0, 1]"}}}},
"lines":{"type":"array","items":{"type":"object","properties":{
 "type":{"type":"integer","description":"0 line strip"},"pose":{"type":"object"},"thickness":{"type":"number"},
 "scale_invariant":{"type":"boolean"},"points":{"type":"array"},"color":{"type":"object"},
 "colors":{"type":"array"},"indices":{"type":"array"}}}},
"arrows":{"type":"array"},"spheres":{"type":"array"},"cylinders":{"type":"array"},"triangles":{"type":"array"},
"texts":{"type":"array"},"models":{"type":"array"}}}}}}"##;

const EGO_SCHEMA: &str = r##"{"title":"bench.EgoSample","type":"object",
"description":"The simulated ego at one frame of a replayed unit",
"properties":{"time_s":{"type":"number","description":"time since the scene start, s"},
"frame":{"type":"integer"},"speed_mps":{"type":"number"},"accel_mps2":{"type":"number"},
"d2r_m":{"type":"number","description":"distance to the logged path, m"},
"collision":{"type":["string","null"],"description":"front, rear or side, where the ego collides"}}}"##;

const LOG_SCHEMA: &str = r##"{"title":"foxglove.Log","type":"object",
"properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},
"level":{"type":"integer","description":"3 = warning"},"message":{"type":"string"},"name":{"type":"string"},
"file":{"type":"string"},"line":{"type":"integer"}}}"##;

fn stamp(ns: u64) -> Value {
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

fn rgba(c: [u8; 3], a: f64) -> Value {
    json!({ "r": c[0] as f64 / 255.0, "g": c[1] as f64 / 255.0, "b": c[2] as f64 / 255.0, "a": a })
}

fn identity_pose() -> Value {
    json!({ "position": { "x": 0.0, "y": 0.0, "z": 0.0 }, "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 } })
}

fn cube(center: [f32; 2], yaw: f64, length: f64, width: f64, colour: [u8; 3]) -> Value {
    json!({
        "pose": {
            "position": { "x": center[0], "y": center[1], "z": 0.75 },
            "orientation": { "x": 0.0, "y": 0.0, "z": (yaw / 2.0).sin(), "w": (yaw / 2.0).cos() },
        },
        "size": { "x": length, "y": width, "z": 1.5 },
        "color": rgba(colour, 0.8),
    })
}

fn line(points: &[Point], origin: Point, thickness: f64, colour: [u8; 3]) -> Value {
    let pts: Vec<Value> = points
        .iter()
        .map(|p| {
            let r = rel(*p, origin);
            json!({ "x": r[0], "y": r[1], "z": 0.0 })
        })
        .collect();
    json!({
        "type": 0, "pose": identity_pose(), "thickness": thickness, "scale_invariant": false,
        "points": pts, "color": rgba(colour, 1.0), "colors": [], "indices": [],
    })
}

fn entity(ns: u64, id: &str, cubes: Vec<Value>, lines: Vec<Value>) -> Value {
    json!({
        "timestamp": stamp(ns), "frame_id": "world", "id": id, "lifetime": { "sec": 0, "nsec": 0 },
        "frame_locked": false, "metadata": [], "arrows": [], "cubes": cubes, "spheres": [], "cylinders": [],
        "lines": lines, "triangles": [], "texts": [], "models": [],
    })
}

/// Writes the units to `out` as MCAP (zstd chunks).
pub fn write_mcap(
    out: &Path,
    units: &[WorstUnit],
    scenes: &HashMap<usize, Scene>,
    frames: &[SimFrames],
) -> Result<(), ReportError> {
    let guard = scenarios::atomic::TempFile::for_target(out)
        .map_err(|source| ReportError::Io { path: out.to_path_buf(), source })?;
    let tmp = guard.path().to_path_buf();
    let err = |e: mcap::McapError| ReportError::Invalid { path: tmp.clone(), what: format!("writing MCAP: {e}") };
    let file = std::fs::File::create(&tmp).map_err(|source| ReportError::Io { path: tmp.clone(), source })?;
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .library(format!("bench-reports {}", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(file))
        .map_err(err)?;
    let scene_schema =
        w.add_schema("foxglove.SceneUpdate", "jsonschema", SCENE_UPDATE_SCHEMA.as_bytes()).map_err(err)?;
    let ego_schema = w.add_schema("bench.EgoSample", "jsonschema", EGO_SCHEMA.as_bytes()).map_err(err)?;
    let log_schema = w.add_schema("foxglove.Log", "jsonschema", LOG_SCHEMA.as_bytes()).map_err(err)?;
    for (k, (u, sim)) in units.iter().zip(frames).enumerate() {
        let scene = &scenes[&u.scene_index];
        let name = u.name();
        let topic = |t: &str| format!("/worst/{name}/{t}");
        let ch_scene = w.add_channel(scene_schema, &topic("scene"), "json", &BTreeMap::new()).map_err(err)?;
        let ch_ego = w.add_channel(ego_schema, &topic("ego"), "json", &BTreeMap::new()).map_err(err)?;
        let ch_log = w.add_channel(log_schema, &topic("events"), "json", &BTreeMap::new()).map_err(err)?;
        let base = (k as u64 + 1) * SLOT_NS;
        let mut seq = 0u32;
        let mut put = |w: &mut mcap::Writer<_>, channel: u16, ns: u64, v: &Value| {
            seq += 1;
            let header =
                mcap::records::MessageHeader { channel_id: channel, sequence: seq, log_time: ns, publish_time: ns };
            w.write_to_known_channel(&header, &serde_json::to_vec(v).expect("JSON values serialise"))
        };
        let origin = scene.frames[0].ego.position;
        let map = &scene.map;
        let mut map_lines: Vec<Value> =
            map.lanes().iter().map(|l| line(&l.centerline, origin, 0.15, [120, 120, 120])).collect();
        for c in map.crosswalks() {
            let mut poly = c.polygon.clone();
            poly.extend(c.polygon.first().copied());
            map_lines.push(line(&poly, origin, 0.2, [230, 230, 230]));
        }
        map_lines.extend(map.stop_lines().iter().map(|s| line(&s.line, origin, 0.3, [250, 250, 250])));
        map_lines.push(line(&scene.ego_path(), origin, 0.2, [255, 255, 255]));
        put(&mut w, ch_scene, base, &json!({ "deletions": [], "entities": [entity(base, "map", vec![], map_lines)] }))
            .map_err(err)?;
        let ext = scene.ego_extent;
        for (i, frame) in scene.frames.iter().enumerate() {
            let ns = base + (i as f64 * scene.dt_s * 1e9).round() as u64;
            // Reactive agents where the run simulated them, the logged ones faint beside them.
            let shown = sim.agents.as_ref().and_then(|a| a.get(i)).unwrap_or(&frame.agents);
            let agents: Vec<Value> = shown
                .iter()
                .map(|a| {
                    cube(rel(a.centroid, origin), a.yaw_rad, a.extent.length_m, a.extent.width_m, kind_colour(a.kind))
                })
                .collect();
            let logged: Vec<Value> = match sim.agents {
                Some(_) => frame
                    .agents
                    .iter()
                    .map(|a| {
                        let mut c = cube(
                            rel(a.centroid, origin),
                            a.yaw_rad,
                            a.extent.length_m,
                            a.extent.width_m,
                            [200, 200, 200],
                        );
                        c["color"] = rgba([200, 200, 200], 0.25);
                        c
                    })
                    .collect(),
                None => vec![],
            };
            let e = &frame.ego;
            let mut entities = vec![
                entity(ns, "agents", agents, vec![]),
                entity(ns, "log_agents", logged, vec![]),
                entity(
                    ns,
                    "log_ego",
                    vec![cube(rel(e.position, origin), e.yaw_rad, ext.length_m, ext.width_m, [200, 200, 200])],
                    vec![],
                ),
                entity(
                    ns,
                    "lights",
                    vec![],
                    frame
                        .traffic_lights
                        .iter()
                        .map(|l| line(&tail(&map.lane(l.lane).centerline, 8.0), origin, 0.5, light_colour(l.state)))
                        .collect(),
                ),
            ];
            if i < sim.position.len() {
                entities.push(entity(
                    ns,
                    "sim_ego",
                    vec![cube(rel(sim.position[i], origin), sim.yaw_rad[i], ext.length_m, ext.width_m, [255, 112, 67])],
                    vec![],
                ));
                let collision = sim.collision[i].as_ref().map(|c| c.0.clone());
                put(
                    &mut w,
                    ch_ego,
                    ns,
                    &json!({
                        "time_s": i as f64 * scene.dt_s, "frame": i, "speed_mps": sim.speed_mps[i],
                        "accel_mps2": sim.accel_mps2[i], "d2r_m": sim.d2r_m[i], "collision": collision,
                    }),
                )
                .map_err(err)?;
                if let Some(event) = sim.event(i, scene.dt_s) {
                    let msg = json!({
                        "timestamp": stamp(ns), "level": 3, "name": name,
                        "message": event,
                        "file": "", "line": 0,
                    });
                    put(&mut w, ch_log, ns, &msg).map_err(err)?;
                }
            }
            put(&mut w, ch_scene, ns, &json!({ "deletions": [], "entities": entities })).map_err(err)?;
        }
        let meta: BTreeMap<String, String> = [
            ("rank", u.rank.to_string()),
            ("planner", u.planner.clone()),
            ("seed", u.seed.to_string()),
            ("scene_index", u.scene_index.to_string()),
            ("scene_id", u.scene_id.clone()),
            ("failure_events", u.failure_events.to_string()),
            ("collision_frames", u.collision_frames.to_string()),
            ("d2r_max_m", format!("{}", u.d2r_max_m)),
            ("topics", format!("/worst/{name}/")),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        w.write_metadata(&mcap::records::Metadata { name: "bench.unit".into(), metadata: meta }).map_err(err)?;
    }
    w.finish().map_err(err)?;
    drop(w);
    guard.commit().map_err(|source| ReportError::Io { path: out.to_path_buf(), source })
}
