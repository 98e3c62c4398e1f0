//! The Rerun recording of the worst units (feature `replay`): one recording per unit, all in one
//! `.rrd` file; what it holds is listed in [`crate::replay`].

use std::collections::HashMap;
use std::path::Path;

use scenarios::{Point, Scene};

use crate::replay::{box_outline, kind_colour, light_colour, rel, tail, SimFrames, WorstUnit};
use crate::ReportError;

/// Writes one Rerun recording per unit into `out` (a `.rrd` file).
pub fn write_rrd(
    out: &Path,
    units: &[WorstUnit],
    scenes: &HashMap<usize, Scene>,
    frames: &[SimFrames],
) -> Result<(), ReportError> {
    let err = |what: String| ReportError::Invalid { path: out.to_path_buf(), what };
    let mut storages = Vec::new();
    for (u, sim) in units.iter().zip(frames) {
        let scene = &scenes[&u.scene_index];
        let (rec, storage) = rerun::RecordingStreamBuilder::new("bench-replay")
            .recording_id(u.name())
            .memory()
            .map_err(|e| err(format!("starting a recording: {e}")))?;
        log_unit(&rec, u, scene, sim).map_err(|e| err(format!("recording {}: {e}", u.name())))?;
        rec.flush_blocking().map_err(|e| err(format!("flushing {}: {e}", u.name())))?;
        storages.push(storage);
    }
    let refs: Vec<&rerun::sink::MemorySinkStorage> = storages.iter().collect();
    let bytes = rerun::sink::MemorySinkStorage::concat_memory_sinks_as_bytes(&refs)
        .map_err(|e| err(format!("encoding: {e}")))?;
    scenarios::atomic::write(out, &bytes).map_err(|source| ReportError::Io { path: out.to_path_buf(), source })
}

fn colour(c: [u8; 3]) -> rerun::Color {
    rerun::Color::from_rgb(c[0], c[1], c[2])
}

fn log_unit(
    rec: &rerun::RecordingStream,
    u: &WorstUnit,
    scene: &Scene,
    sim: &SimFrames,
) -> Result<(), rerun::RecordingStreamError> {
    let origin = scene.frames[0].ego.position;
    let map = &scene.map;
    let strips = |lines: Vec<Vec<Point>>| -> Vec<Vec<[f32; 2]>> {
        lines.into_iter().map(|l| l.into_iter().map(|p| rel(p, origin)).collect()).collect()
    };
    rec.log_static(
        "description",
        &rerun::TextDocument::new(format!(
            "Rank {} of the worst units: planner {}, seed {}, scene {} (`{}`). {} failure events, {} colliding \
             frames, largest distance to the logged path {:.2} m. Coordinates are metres from the scene's first \
             logged ego position.",
            u.rank, u.planner, u.seed, u.scene_index, u.scene_id, u.failure_events, u.collision_frames, u.d2r_max_m
        )),
    )?;
    rec.log_static(
        "map/lanes",
        &rerun::LineStrips2D::new(strips(map.lanes().iter().map(|l| l.centerline.clone()).collect()))
            .with_colors([rerun::Color::from_rgb(120, 120, 120)])
            .with_radii([0.08]),
    )?;
    let closed = |p: &Vec<Point>| {
        let mut v = p.clone();
        if let Some(first) = p.first() {
            v.push(*first);
        }
        v
    };
    rec.log_static(
        "map/crosswalks",
        &rerun::LineStrips2D::new(strips(map.crosswalks().iter().map(|c| closed(&c.polygon)).collect()))
            .with_colors([rerun::Color::from_rgb(230, 230, 230)])
            .with_radii([0.1]),
    )?;
    rec.log_static(
        "map/stop_lines",
        &rerun::LineStrips2D::new(strips(map.stop_lines().iter().map(|s| s.line.clone()).collect()))
            .with_colors([rerun::Color::from_rgb(250, 250, 250)])
            .with_radii([0.15]),
    )?;
    rec.log_static(
        "log/ego_path",
        &rerun::LineStrips2D::new(strips(vec![scene.ego_path()]))
            .with_colors([rerun::Color::from_rgb(255, 255, 255)])
            .with_radii([0.1]),
    )?;
    let ext = scene.ego_extent;
    for (i, frame) in scene.frames.iter().enumerate() {
        rec.set_time_sequence("frame", i as i64);
        rec.set_duration_secs("time", i as f64 * scene.dt_s);
        let e = &frame.ego;
        rec.log(
            "log/ego",
            &rerun::LineStrips2D::new([box_outline(e.position, e.yaw_rad, ext.length_m, ext.width_m, origin)])
                .with_colors([rerun::Color::from_rgb(200, 200, 200)])
                .with_radii([0.05]),
        )?;
        // Reactive agents where the run simulated them, the logged ones faint beside them.
        let shown = sim.agents.as_ref().and_then(|a| a.get(i)).unwrap_or(&frame.agents);
        rec.log(
            "agents",
            &rerun::LineStrips2D::new(
                shown.iter().map(|a| box_outline(a.centroid, a.yaw_rad, a.extent.length_m, a.extent.width_m, origin)),
            )
            .with_colors(shown.iter().map(|a| colour(kind_colour(a.kind))))
            .with_radii([0.08]),
        )?;
        if sim.agents.is_some() {
            rec.log(
                "log/agents",
                &rerun::LineStrips2D::new(
                    frame
                        .agents
                        .iter()
                        .map(|a| box_outline(a.centroid, a.yaw_rad, a.extent.length_m, a.extent.width_m, origin)),
                )
                .with_colors([rerun::Color::from_unmultiplied_rgba(200, 200, 200, 70)])
                .with_radii([0.04]),
            )?;
        }
        let lights: Vec<(Vec<[f32; 2]>, rerun::Color)> = frame
            .traffic_lights
            .iter()
            .map(|l| {
                let pts = tail(&map.lane(l.lane).centerline, 8.0).into_iter().map(|p| rel(p, origin)).collect();
                (pts, colour(light_colour(l.state)))
            })
            .collect();
        rec.log(
            "lights",
            &rerun::LineStrips2D::new(lights.iter().map(|(p, _)| p.clone()))
                .with_colors(lights.iter().map(|(_, c)| *c))
                .with_radii([0.25]),
        )?;
        if i < sim.position.len() {
            rec.log(
                "sim/ego",
                &rerun::LineStrips2D::new([box_outline(
                    sim.position[i],
                    sim.yaw_rad[i],
                    ext.length_m,
                    ext.width_m,
                    origin,
                )])
                .with_colors([rerun::Color::from_rgb(255, 112, 67)])
                .with_radii([0.12]),
            )?;
            rec.log(
                "sim/trail",
                &rerun::LineStrips2D::new([sim.position[..=i].iter().map(|p| rel(*p, origin)).collect::<Vec<_>>()])
                    .with_colors([rerun::Color::from_rgb(255, 112, 67)])
                    .with_radii([0.06]),
            )?;
            rec.log("plots/speed_mps", &rerun::Scalars::new([sim.speed_mps[i]]))?;
            rec.log("plots/accel_mps2", &rerun::Scalars::new([sim.accel_mps2[i]]))?;
            rec.log("plots/d2r_m", &rerun::Scalars::new([sim.d2r_m[i]]))?;
            if let Some(event) = sim.event(i, scene.dt_s) {
                rec.log("events/collision", &rerun::TextLog::new(event).with_level(rerun::TextLogLevel::WARN))?;
                rec.log(
                    "events/collision_marker",
                    &rerun::Points2D::new([rel(sim.position[i], origin)])
                        .with_colors([rerun::Color::from_rgb(255, 0, 0)])
                        .with_radii([1.0]),
                )?;
            }
        }
    }
    Ok(())
}
