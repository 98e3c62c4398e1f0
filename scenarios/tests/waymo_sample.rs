//! The Waymo Open Motion loader on the real scenario in `../shared/data/waymo-motion` (skipped
//! with a message where that folder is absent: a fresh clone alone does not have it).

use std::path::{Path, PathBuf};

use prost::Message;
use scenarios::waymo::proto::Scenario;
use scenarios::waymo::tfrecord::{frame, Records};
use scenarios::waymo::{count_scenes, read_scenes};
use scenarios::{LightState, Scene, SceneError, TrafficControl};

mod common;

fn sample() -> Option<PathBuf> {
    common::shared_data("waymo-motion/motion_data_one_scenario.tfrecord")
}

fn read(path: &Path) -> Result<Vec<Scene>, SceneError> {
    common::collect(|p, v| read_scenes(p, v), path)
}

/// The sample's one record, decoded directly.
fn raw(path: &Path) -> Scenario {
    let bytes = Records::open(path).unwrap().next_record().unwrap().unwrap();
    Scenario::decode(bytes.as_slice()).unwrap()
}

#[test]
fn the_sample_scenario_reads_as_documented() {
    let Some(path) = sample() else { return };
    assert_eq!(count_scenes(&path).unwrap(), 1);
    let scenes = read(&path).unwrap();
    assert_eq!(scenes.len(), 1);
    let s = &scenes[0];
    let stats = scenarios::stats::scene_stats(s);
    assert_eq!(s.frames.len(), 91);
    assert!((s.dt_s - 0.1).abs() < 1e-3, "dt {}", s.dt_s);
    assert_eq!(stats.tracks, 83, "82 agent tracks and the ego's own track");
    assert_eq!(s.map.lanes().len(), 199);
    assert_eq!(s.map.crosswalks().len(), 4);

    // The ego is track index 82, state for state.
    let raw = raw(&path);
    assert_eq!(raw.sdc_track_index, Some(82));
    let sdc = &raw.tracks[82];
    assert_eq!(s.ego_track_id, Some(sdc.id.unwrap() as u64));
    for (f, st) in s.frames.iter().zip(&sdc.states) {
        assert_eq!(f.ego.position.x, st.center_x.unwrap());
        assert_eq!(f.ego.position.y, st.center_y.unwrap());
    }
    assert!((s.ego_extent.length_m - sdc.states[0].length.unwrap() as f64).abs() < 1e-6);
    // Invalid states are absent agents: each frame holds exactly the other tracks' valid states,
    // and no agent sits at the origin.
    for (k, f) in s.frames.iter().enumerate() {
        let valid = raw.tracks.iter().enumerate().filter(|(i, t)| *i != 82 && t.states[k].valid == Some(true)).count();
        assert_eq!(f.agents.len(), valid, "frame {k}");
        assert!(f.agents.iter().all(|a| a.centroid.norm() > 1.0));
    }
    // Traffic-light states every step, on signalled lanes of the map.
    assert!(s.frames.iter().all(|f| !f.traffic_lights.is_empty()));
    for l in s.frames.iter().flat_map(|f| &f.traffic_lights) {
        assert_eq!(s.map.lane(l.lane).traffic_control, TrafficControl::Signal);
    }
    assert!(s.frames.iter().flat_map(|f| &f.traffic_lights).any(|l| l.state != LightState::Unknown));
    // Lane topology and boundaries survive conversion.
    let lanes = s.map.lanes();
    assert!(lanes.iter().filter(|l| !l.successors.is_empty()).count() > 100);
    assert!(lanes.iter().any(|l| l.traffic_control == TrafficControl::Stop), "the stop signs' lanes");
    for l in lanes {
        assert_eq!(l.left_boundary.len(), l.centerline.len());
        for s in &l.successors {
            assert!(lanes[s.0 as usize].predecessors.contains(&l.id) || lanes[s.0 as usize].predecessors.is_empty());
        }
    }
    let ego_lane = s.map.nearest_lanes(s.frames[0].ego.position, 5.0, 1);
    assert!(!ego_lane.is_empty(), "the ego starts on a lane");
    // Road edges are read with the road on their left: the logged ego's centre is on the road
    // side of its nearest edge all scene long (a flipped convention would put it off).
    assert!(s.map.data().road_edges.len() > 20, "{} road edges", s.map.data().road_edges.len());
    let mut judged = 0;
    for f in &s.frames {
        if let Some(d) = s.map.road_edge_side(f.ego.position) {
            assert!(d < 0.0, "the ego's centre {:?} is {d:.2} m off the road", f.ego.position);
            judged += 1;
        }
    }
    assert!(judged > 0, "some frame is within reach of a road edge");
}

#[test]
fn the_sample_survives_an_mcap_round_trip() {
    let Some(path) = sample() else { return };
    let scenes = read(&path).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("waymo.mcap");
    scenarios::store::write_scenes(&file, &scenes).unwrap();
    assert_eq!(scenarios::store::read_all(&file).unwrap(), scenes);
}

#[test]
fn damaged_copies_are_refused_with_the_file_and_record_named() {
    let Some(path) = sample() else { return };
    let bytes = std::fs::read(&path).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("broken.tfrecord");
    let expect = |data: &[u8], want: &str| {
        std::fs::write(&copy, data).unwrap();
        let err = read(&copy).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, SceneError::Corrupt { .. }), "{msg}");
        assert!(msg.contains("broken.tfrecord") && msg.contains("record 0") && msg.contains(want), "{msg}");
    };
    expect(&bytes[..bytes.len() / 2], "truncated");
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 3] ^= 0x04;
    expect(&flipped, "data CRC mismatch");
    let mut flipped = bytes.clone();
    flipped[3] ^= 0x80;
    expect(&flipped, "length CRC mismatch");
    // Bad protobuf behind valid CRCs.
    let payload = &bytes[12..bytes.len() - 4];
    expect(&frame(&payload[..payload.len() - 7]), "not a Scenario protobuf");
    // A non-finite coordinate in a valid state.
    let mut scenario = raw(&path);
    let (t, k) = (5, scenario.tracks[5].states.iter().position(|s| s.valid == Some(true)).unwrap());
    scenario.tracks[t].states[k].center_y = Some(f64::INFINITY);
    expect(&frame(&scenario.encode_to_vec()), &format!("track {t}, step {k}: non-finite"));
}

#[test]
fn mutated_records_never_panic() {
    let Some(path) = sample() else { return };
    let bytes = std::fs::read(&path).unwrap();
    let payload = &bytes[12..bytes.len() - 4];
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("mutated.tfrecord");
    let (mut rejected, mut read_ok) = (0, 0);
    // Deterministic byte flips and truncations of the protobuf, re-framed with valid CRCs so
    // they reach the decoder and the conversion; each must give an error or a scene.
    for k in 0..150usize {
        let mut p = payload.to_vec();
        if k % 5 == 4 {
            p.truncate((k * 104_729) % p.len());
        } else {
            let at = (k * 7919 * 13) % p.len();
            p[at] ^= 1 << (k % 8);
        }
        std::fs::write(&copy, frame(&p)).unwrap();
        match std::panic::catch_unwind(|| read(&copy)) {
            Err(_) => panic!("mutation {k} panicked"),
            Ok(Err(_)) => rejected += 1,
            Ok(Ok(_)) => read_ok += 1,
        }
    }
    assert!(rejected > 0 && read_ok > 0, "{rejected} rejected, {read_ok} read");
}
