//! The Argoverse 2 loader on the real scenario in `../shared/data/av2-forecasting` (skipped with a
//! message where that folder is absent: a fresh clone alone does not have it).

use std::path::{Path, PathBuf};

use polars::prelude::*;
use polars_io::prelude::{ParquetReader, ParquetWriter, SerReader};
use scenarios::av2::{count_scenes, read_scenes};
use scenarios::{AgentKind, Scene, SceneError};

const ID: &str = "0a1e6f0a-1817-4a98-b02e-db8c9327d151";

mod common;

fn sample() -> Option<PathBuf> {
    common::shared_data(&format!("av2-forecasting/{ID}"))
}

fn read(path: &Path) -> Result<Vec<Scene>, SceneError> {
    common::collect(|p, v| read_scenes(p, v), path)
}

fn parquet_name() -> String {
    format!("scenario_{ID}.parquet")
}

fn map_name() -> String {
    format!("log_map_archive_{ID}.json")
}

/// A writable copy of the scenario folder inside `tmp`.
fn copy(from: &Path, tmp: &Path) -> PathBuf {
    let to = tmp.join(ID);
    std::fs::create_dir_all(&to).unwrap();
    for name in [parquet_name(), map_name()] {
        std::fs::write(to.join(&name), std::fs::read(from.join(&name)).unwrap()).unwrap();
    }
    to
}

#[test]
fn the_sample_scenario_reads_as_documented() {
    let Some(dir) = sample() else { return };
    // The scenario folder itself, or the split folder holding it.
    assert_eq!(count_scenes(&dir).unwrap(), 1);
    assert_eq!(count_scenes(dir.parent().unwrap()).unwrap(), 1);
    let scenes = read(&dir).unwrap();
    let s = &scenes[0];
    assert_eq!(s.id, format!("argoverse2:{ID}"), "scenario_id equals the folder name");
    assert_eq!(s.frames.len(), 110);
    assert!((s.dt_s - 0.1).abs() < 1e-3, "dt {}", s.dt_s);
    let stats = scenarios::stats::scene_stats(s);
    assert_eq!(stats.tracks, 58, "57 agent tracks and the AV");
    assert_eq!(s.map.lanes().len(), 71);
    assert_eq!(s.map.crosswalks().len(), 6);
    // The map's two drivable areas hold the logged ego's centre in every frame.
    assert_eq!(s.map.drivable_areas().len(), 2);
    for f in &s.frames {
        let inside = s.map.drivable_areas().iter().any(|a| scenarios::geometry::point_in_polygon(f.ego.position, a));
        assert!(inside, "the ego at {:?} is in no drivable area", f.ego.position);
    }
    assert!(s.ego_track_id.is_some());
    // Per-type box sizes, kinds from object_type, no lights (the dataset records none).
    let agents: Vec<_> = s.frames.iter().flat_map(|f| &f.agents).collect();
    assert!(agents.iter().any(|a| a.kind == AgentKind::Car && a.extent.length_m > 4.0));
    assert!(agents.iter().any(|a| a.kind == AgentKind::Pedestrian && a.extent.length_m < 1.0));
    assert!(s.frames.iter().all(|f| f.traffic_lights.is_empty()));
    assert_eq!(stats.events.log_collisions, 0, "the typical sizes do not make the log collide");
    // The ego drives along a lane of the map, heading with its direction of travel.
    let driven: f64 = s.frames.windows(2).map(|w| w[0].ego.position.distance(w[1].ego.position)).sum();
    assert!(driven > 40.0, "ego drove {driven:.1} m");
    for f in s.frames.iter().step_by(10) {
        assert!(s.map.aligned_lane(f.ego.position, f.ego.yaw_rad, 3.0).is_some(), "ego off the lanes at {:?}", f.ego);
    }
    // Lane graph: successors and neighbours point into the map; neighbours run the same way.
    let lanes = s.map.lanes();
    assert!(lanes.iter().filter(|l| !l.successors.is_empty()).count() > 30);
    for l in lanes {
        for n in l.left_neighbours.iter().chain(&l.right_neighbours) {
            let (a, b) = (&l.centerline, &lanes[n.0 as usize].centerline);
            let d = |p: &Vec<scenarios::Point>| *p.last().unwrap() - p[0];
            assert!(d(a).dot(d(b)) > 0.0);
        }
    }
}

#[test]
fn the_sample_survives_an_mcap_round_trip() {
    let Some(dir) = sample() else { return };
    let scenes = read(&dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("av2.mcap");
    scenarios::store::write_scenes(&file, &scenes).unwrap();
    assert_eq!(scenarios::store::read_all(&file).unwrap(), scenes);
}

fn expect_corrupt(dir: &Path, file: &str, want: &str) {
    let err = read(dir).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, SceneError::Corrupt { .. }), "{msg}");
    assert!(msg.contains(file) && msg.contains(want), "expected `{file}` and `{want}` in: {msg}");
}

#[test]
fn damaged_copies_are_refused_with_the_file_named() {
    let Some(dir) = sample() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let copy = copy(&dir, tmp.path());
    let (pq, map) = (copy.join(parquet_name()), copy.join(map_name()));
    let (pq_bytes, map_bytes) = (std::fs::read(&pq).unwrap(), std::fs::read(&map).unwrap());

    std::fs::write(&pq, &pq_bytes[..pq_bytes.len() / 2]).unwrap();
    expect_corrupt(&copy, &parquet_name(), "not a readable parquet file");
    // A flipped bit in the footer's length field.
    let mut flipped = pq_bytes.clone();
    let n = flipped.len();
    flipped[n - 6] ^= 0x40;
    std::fs::write(&pq, &flipped).unwrap();
    expect_corrupt(&copy, &parquet_name(), "not a readable parquet file");
    std::fs::write(&pq, &pq_bytes).unwrap();

    std::fs::write(&map, &map_bytes[..map_bytes.len() - 100]).unwrap();
    expect_corrupt(&copy, &map_name(), "not an Argoverse 2 map");
    let text = String::from_utf8(map_bytes.clone()).unwrap().replacen("\"x\": -4", "\"x\": \"-4", 1);
    std::fs::write(&map, text).unwrap();
    expect_corrupt(&copy, &map_name(), "not an Argoverse 2 map");
    std::fs::write(&map, &map_bytes).unwrap();

    // Tables with a missing column, a wrong dtype and a non-finite coordinate.
    let original = ParquetReader::new(std::fs::File::open(dir.join(parquet_name())).unwrap()).finish().unwrap();
    let write = |mut df: DataFrame| {
        ParquetWriter::new(std::fs::File::create(&pq).unwrap()).finish(&mut df).unwrap();
    };
    write(original.drop("heading").unwrap());
    expect_corrupt(&copy, &parquet_name(), "missing column `heading`");
    let mut df = original.clone();
    let as_text = df.column("timestep").unwrap().cast(&DataType::String).unwrap();
    df.with_column(as_text).unwrap();
    write(df);
    expect_corrupt(&copy, &parquet_name(), "column `timestep`: expected i64");
    let mut df = original.clone();
    let xs: Vec<f64> = df
        .column("position_x")
        .unwrap()
        .f64()
        .unwrap()
        .into_no_null_iter()
        .enumerate()
        .map(|(i, x)| if i == 17 { f64::NAN } else { x })
        .collect();
    df.with_column(Column::new("position_x".into(), xs)).unwrap();
    write(df);
    expect_corrupt(&copy, &parquet_name(), "column `position_x`, row 17: non-finite");
}

#[test]
fn mutated_files_never_panic() {
    let Some(dir) = sample() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let copy = copy(&dir, tmp.path());
    let mut rejected = 0;
    // Deterministic byte flips over both files: each must give an error or a scene.
    for name in [parquet_name(), map_name()] {
        let path = copy.join(&name);
        let original = std::fs::read(&path).unwrap();
        for k in 0..60usize {
            let mut bytes = original.clone();
            let at = (k * 7919 * 31) % bytes.len();
            bytes[at] ^= 1 << (k % 8);
            std::fs::write(&path, &bytes).unwrap();
            match std::panic::catch_unwind(|| read(&copy)) {
                Err(_) => panic!("{name}: flip {k} at byte {at} panicked"),
                Ok(Err(_)) => rejected += 1,
                Ok(Ok(_)) => {}
            }
        }
        std::fs::write(&path, &original).unwrap();
    }
    assert!(rejected > 0, "no flip was detected at all");
}

#[test]
fn every_byte_of_the_parquet_footer_damaged_gives_an_error_or_a_scene() {
    let Some(dir) = sample() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let copy = copy(&dir, tmp.path());
    let path = copy.join(parquet_name());
    let original = std::fs::read(&path).unwrap();
    // The footer (thrift metadata, its length, `PAR1`) is where polars panicked on a changed byte.
    for at in original.len().saturating_sub(150)..original.len() {
        for value in [original[at] ^ 0x01, 0xff] {
            let mut bytes = original.clone();
            bytes[at] = value;
            std::fs::write(&path, &bytes).unwrap();
            if let Err(p) = std::panic::catch_unwind(|| read(&copy)) {
                panic!("byte {at} set to {value:#04x} panicked: {:?}", p.downcast_ref::<String>());
            }
        }
    }
}
