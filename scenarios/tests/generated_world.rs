//! Invariants of the generated world, checked on the scenes as stored (log and map).

use std::collections::HashMap;

use scenarios::generated::{generate, generate_with_report, Split, FRAMES_PER_SCENE, PERCEPTION_RADIUS_M};
use scenarios::geometry::{wrap_angle, Point};
use scenarios::stats::{scene_events, scene_hash};
use scenarios::{AgentKind, LightState, Scene, TrafficControl};

fn sample() -> Vec<Scene> {
    let mut v: Vec<Scene> = (0..16).map(|i| generate(Split::Heldout, i).unwrap()).collect();
    v.extend((0..4).map(|i| generate(Split::Train, i).unwrap()));
    v
}

#[test]
fn generation_is_deterministic() {
    let a = generate(Split::Heldout, 11).unwrap();
    let b = generate(Split::Heldout, 11).unwrap();
    assert_eq!(a, b);
    assert_eq!(scene_hash(&a), scene_hash(&b));
    let c = generate(Split::Heldout, 12).unwrap();
    assert_ne!(scene_hash(&a), scene_hash(&c));
}

#[test]
fn splits_use_disjoint_maps() {
    let heldout: Vec<u64> = (0..100).map(|i| Split::Heldout.map_seed(i)).collect();
    assert!((0..16_000).map(|i| Split::Train.map_seed(i)).all(|s| !heldout.contains(&s)));
    let h = generate(Split::Heldout, 0).unwrap();
    let t = generate(Split::Train, 0).unwrap();
    assert_ne!(h.map.id(), t.map.id());
    assert_ne!(h.map.data(), t.map.data());
}

#[test]
fn scenes_have_the_documented_shape() {
    for s in sample() {
        assert_eq!(s.frames.len(), FRAMES_PER_SCENE, "{}", s.id);
        assert!((s.dt_s - 0.1).abs() < 1e-12);
        for (k, f) in s.frames.iter().enumerate() {
            assert!((f.timestamp_s - k as f64 * 0.1).abs() < 1e-6, "{} frame {k}", s.id);
            let mut ids: Vec<u64> = f.agents.iter().map(|a| a.track_id).collect();
            ids.sort();
            ids.dedup();
            assert_eq!(ids.len(), f.agents.len(), "{}: duplicate track in frame {k}", s.id);
            for a in &f.agents {
                assert!(a.centroid.distance(f.ego.position) <= PERCEPTION_RADIUS_M + 1e-6);
                assert!(a.extent.length_m > 0.2 && a.extent.width_m > 0.2);
            }
            for l in &f.traffic_lights {
                assert_eq!(s.map.lane(l.lane).traffic_control, TrafficControl::Signal);
            }
        }
        // Lane topology is consistent both ways.
        for lane in s.map.lanes() {
            for succ in &lane.successors {
                assert!(s.map.lane(*succ).predecessors.contains(&lane.id));
            }
            for n in &lane.left_neighbours {
                assert!(s.map.lane(*n).right_neighbours.contains(&lane.id));
            }
        }
    }
}

#[test]
fn logs_never_collide_and_the_ego_drives_like_a_person() {
    for s in sample() {
        let ev = scene_events(&s);
        assert_eq!(ev.log_collisions, 0, "{}", s.id);
        let travelled: f64 = s.frames.windows(2).map(|w| w[0].ego.position.distance(w[1].ego.position)).sum();
        assert!(travelled > 50.0, "{}: the ego drives only {travelled:.1} m", s.id);
        for w in s.frames.windows(2) {
            let a = (w[1].ego.speed_mps - w[0].ego.speed_mps) / s.dt_s;
            assert!(a.abs() <= 4.0 + 1e-6, "{}: ego acceleration {a:.2} m/s²", s.id);
            let yaw_rate = wrap_angle(w[1].ego.yaw_rad - w[0].ego.yaw_rad) / s.dt_s;
            assert!(yaw_rate.abs() < 1.2, "{}: ego yaw rate {yaw_rate:.2} rad/s", s.id);
        }
    }
}

#[test]
fn speeds_are_plausible_and_nothing_teleports() {
    for s in sample() {
        let mut last: HashMap<u64, (usize, Point, f64)> = HashMap::new();
        for (k, f) in s.frames.iter().enumerate() {
            assert!((0.0..=20.0).contains(&f.ego.speed_mps), "{}: ego speed {}", s.id, f.ego.speed_mps);
            if k > 0 {
                let step = f.ego.position.distance(s.frames[k - 1].ego.position);
                let expect = 0.5 * (f.ego.speed_mps + s.frames[k - 1].ego.speed_mps) * s.dt_s;
                assert!(
                    (step - expect).abs() < 0.05 + 0.01 * expect,
                    "{} frame {k}: ego moved {step:.3} m at speed {expect:.3}",
                    s.id
                );
            }
            for a in &f.agents {
                let v = a.speed_mps();
                let limit = if a.kind == AgentKind::Pedestrian { 2.5 } else { 20.0 };
                assert!(v <= limit, "{}: {:?} {} at {v:.1} m/s", s.id, a.kind, a.track_id);
                if let Some((k0, p0, v0)) = last.get(&a.track_id) {
                    if *k0 + 1 == k {
                        let moved = a.centroid.distance(*p0);
                        let bound = (v0.max(v) + 0.5) * s.dt_s + 0.05;
                        assert!(moved <= bound, "{} frame {k}: track {} jumped {moved:.2} m", s.id, a.track_id);
                    }
                }
                last.insert(a.track_id, (k, a.centroid, v));
            }
        }
    }
}

/// No vehicle, the ego included, drives over the end of a lane whose light is red.
#[test]
fn red_lights_are_obeyed() {
    let mut checked = 0;
    for s in sample() {
        let lane_ends: Vec<(scenarios::LaneId, Point, Point)> = s
            .map
            .lanes()
            .iter()
            .filter(|l| l.traffic_control == TrafficControl::Signal)
            .map(|l| {
                let n = l.centerline.len();
                let dir = l.centerline[n - 1] - l.centerline[n - 2];
                (l.id, l.centerline[n - 1], dir * (1.0 / dir.norm()))
            })
            .collect();
        for k in 0..s.frames.len() - 1 {
            let (f0, f1) = (&s.frames[k], &s.frames[k + 1]);
            let mut movers: Vec<(String, Point, Point, f64, f64)> =
                vec![("ego".into(), f0.ego.position, f1.ego.position, f0.ego.yaw_rad, s.ego_extent.length_m)];
            for a in f0.agents.iter().filter(|a| a.kind.is_vehicle()) {
                if let Some(b) = f1.agents.iter().find(|b| b.track_id == a.track_id) {
                    movers.push((a.track_id.to_string(), a.centroid, b.centroid, a.yaw_rad, a.extent.length_m));
                }
            }
            for (lane, end, dir) in &lane_ends {
                if f0.light_of(*lane) != Some(LightState::Red) || f1.light_of(*lane) != Some(LightState::Red) {
                    continue;
                }
                for (who, p0, p1, yaw, len) in &movers {
                    if wrap_angle(yaw - dir.heading()).abs() > 0.6 {
                        continue;
                    }
                    let front0 = *p0 + Point::from_heading(*yaw) * (0.5 * len);
                    let front1 = *p1 + Point::from_heading(*yaw) * (0.5 * len);
                    let (u0, u1) = ((front0 - *end).dot(*dir), (front1 - *end).dot(*dir));
                    if dir.cross(front0 - *end).abs() < 1.5 {
                        checked += 1;
                        assert!(
                            !(u0 < -0.6 && u1 > 0.0),
                            "{} frame {k}: {who} runs the red light of lane {lane:?}",
                            s.id
                        );
                    }
                }
            }
        }
    }
    assert!(checked > 1000, "only {checked} vehicle steps next to a red light: the test checks nothing");
}

#[test]
fn agents_rarely_overlap_each_other() {
    let mut frames = 0;
    let mut overlaps = 0;
    for i in 0..16 {
        let (s, report) = generate_with_report(Split::Heldout, i).unwrap();
        frames += s.frames.len();
        overlaps += report.agent_overlaps;
    }
    assert!((overlaps as f64) < 0.01 * frames as f64, "{overlaps} agent overlaps in {frames} frames");
}

#[test]
fn road_surfaces_and_junction_boxes_hold_every_logged_ego() {
    for s in sample() {
        let areas = s.map.drivable_areas();
        assert!(!areas.is_empty(), "{}: no drivable areas", s.id);
        for (t, f) in s.frames.iter().enumerate() {
            let inside = areas.iter().any(|a| scenarios::geometry::point_in_polygon(f.ego.position, a));
            assert!(
                inside,
                "{} frame {t}: the ego at {:?} is on no road surface or junction box",
                s.id, f.ego.position
            );
        }
    }
}

#[test]
fn map_queries_find_the_ego_lane() {
    let s = generate(Split::Heldout, 5).unwrap();
    let on_lane = s.frames.iter().filter(|f| s.map.aligned_lane(f.ego.position, f.ego.yaw_rad, 2.5).is_some()).count();
    assert!(on_lane as f64 > 0.9 * s.frames.len() as f64, "ego on a lane in {on_lane} frames");
    let ego = s.frames[0].ego.position;
    let lanes = s.map.nearest_lanes(ego, 35.0, 30);
    assert!(!lanes.is_empty() && lanes.len() <= 30);
    assert!(lanes.windows(2).all(|w| w[0].1 <= w[1].1));
    assert!(s.map.nearest_crosswalks(ego, 200.0, 20).len() <= 20);
}
