//! The Lyft Level 5 loader on the real sample log in `../shared/data/l5kit-sample` (skipped with a
//! message where that folder is absent: a fresh clone alone does not have it).

use std::path::PathBuf;

use scenarios::lyft::{count_scenes, read_scenes};
use scenarios::{AgentKind, SceneError};

mod common;

fn sample() -> Option<PathBuf> {
    common::shared_data("l5kit-sample/single_scene.zarr")
}

#[test]
fn the_sample_scene_reads_as_documented() {
    let Some(dir) = sample() else { return };
    assert_eq!(count_scenes(&dir).unwrap(), 1);
    let scenes = common::collect(|p, v| read_scenes(p, v), &dir).unwrap();
    let s = &scenes[0];
    assert!(s.id.contains("host-a101"), "{}", s.id);
    assert_eq!(s.frames.len(), 248);
    assert!((s.dt_s - 0.1).abs() < 0.005, "dt {}", s.dt_s);
    let rows: usize = s.frames.iter().map(|f| f.agents.len()).sum();
    assert_eq!(rows, 20802, "every agent row is kept");
    let per_frame = rows as f64 / 248.0;
    assert!((80.0..90.0).contains(&per_frame), "{per_frame} agents per frame");
    let driven: f64 = s.frames.windows(2).map(|w| w[0].ego.position.distance(w[1].ego.position)).sum();
    assert!((driven - 268.0).abs() < 5.0, "ego drove {driven:.1} m");
    let speeds: Vec<f64> = s.frames.iter().map(|f| f.ego.speed_mps).collect();
    assert!(speeds.iter().all(|v| (5.0..14.0).contains(v)), "ego speeds {:?}", &speeds[..5]);
    // The heading agrees with the direction of travel.
    for w in s.frames.windows(2).step_by(20) {
        let dir = (w[1].ego.position - w[0].ego.position).heading();
        assert!(scenarios::geometry::wrap_angle(dir - w[0].ego.yaw_rad).abs() < 0.2);
    }
    // The sample's semantic map is a 40-byte mock holding one lane with no id and no geo frame.
    assert_eq!(s.map.lanes().len(), 1);
    assert!(s.map.lanes()[0].centerline.iter().all(|p| p.x.is_finite() && p.y.is_finite()));
    let kinds = |k: AgentKind| s.frames.iter().flat_map(|f| &f.agents).filter(|a| a.kind == k).count();
    assert!(kinds(AgentKind::Car) > 5000, "cars {}", kinds(AgentKind::Car));
    assert!(s.frames.iter().flat_map(|f| &f.agents).all(|a| a.extent.length_m >= 0.0 && a.centroid.x.is_finite()));
}

#[test]
fn damaged_datasets_are_refused_with_the_file_named() {
    let Some(dir) = sample() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("broken.zarr");
    copy_dir(&dir, &copy);
    let chunk = copy.join("agents/0");
    let bytes = std::fs::read(&chunk).unwrap();
    std::fs::write(&chunk, &bytes[..bytes.len() / 2]).unwrap();
    let err = read_scenes(&copy, |_| Ok(())).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, SceneError::Corrupt { .. }), "{msg}");
    assert!(msg.contains("agents/0") && msg.contains("truncated"), "{msg}");
}

fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
            let mut perm = std::fs::metadata(&target).unwrap().permissions();
            #[allow(clippy::permissions_set_readonly_false)]
            perm.set_readonly(false);
            std::fs::set_permissions(&target, perm).unwrap();
        }
    }
}

#[test]
fn mutated_chunks_never_panic() {
    let Some(dir) = sample() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("mutated.zarr");
    copy_dir(&dir, &copy);
    let original = std::fs::read(dir.join("frames/0")).unwrap();
    let mut rejected = 0;
    // A deterministic sweep of single-byte flips over the frames chunk, header included. Blosc
    // and LZ4 carry no checksum, so a flip inside the compressed data may decode to other
    // numbers; every flip must give an error or a scene, never a panic.
    for k in 0..120 {
        let mut bytes = original.clone();
        let at = (k * 7919) % bytes.len();
        bytes[at] ^= 1 << (k % 8);
        std::fs::write(copy.join("frames/0"), &bytes).unwrap();
        let result = std::panic::catch_unwind(|| read_scenes(&copy, |_| Ok(())));
        match result {
            Err(_) => panic!("flip {k} at byte {at} panicked"),
            Ok(Err(_)) => rejected += 1,
            Ok(Ok(_)) => {}
        }
    }
    assert!(rejected > 0, "no flip was detected at all");
}

#[test]
fn the_sample_survives_an_mcap_round_trip() {
    let Some(dir) = sample() else { return };
    let scenes = common::collect(|p, v| read_scenes(p, v), &dir).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("lyft.mcap");
    scenarios::store::write_scenes(&path, &scenes).unwrap();
    assert_eq!(scenarios::store::read_all(&path).unwrap(), scenes);
}

/// A copy of the sample whose `ARRAY/.zarray` has `edit` applied to its JSON.
fn with_zarray(array: &str, edit: impl Fn(&mut serde_json::Value)) -> Option<(tempfile::TempDir, PathBuf)> {
    let dir = sample()?;
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("edited.zarr");
    copy_dir(&dir, &copy);
    let path = copy.join(array).join(".zarray");
    let mut z: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut z);
    std::fs::write(&path, serde_json::to_string(&z).unwrap()).unwrap();
    Some((tmp, copy))
}

fn refused(copy: &std::path::Path, wants: &[&str]) {
    let result = std::panic::catch_unwind(|| read_scenes(copy, |_| Ok(())));
    let err = result.expect("an error, not a panic").expect_err("the edited dataset is refused").to_string();
    for want in wants {
        assert!(err.contains(want), "`{want}` not in: {err}");
    }
}

#[test]
fn impossible_chunk_sizes_are_refused_not_panics() {
    // 0 divided by before; 2^62 overflowed the chunk's byte size. Now the first is refused at the
    // `.zarray`, the second where chunk 0 turns out to hold fewer records than that.
    for (chunks, wants) in [(0u64, ["agents/.zarray", "chunks of 0 records"]), (1 << 62, ["agents/0", "chunk holds"])] {
        let Some((_tmp, copy)) = with_zarray("agents", |z| z["chunks"] = serde_json::json!([chunks])) else { return };
        refused(&copy, &wants);
    }
}

#[test]
fn fields_of_another_shape_are_refused_not_read_at_the_wrong_offsets() {
    // A centroid of three values shifts every later field: read before as 6,872 tracks and 129
    // log collisions out of 1,653 tracks.
    let centroid = |z: &mut serde_json::Value| z["dtype"][0] = serde_json::json!(["centroid", "<f8", [3]]);
    let Some((_tmp, copy)) = with_zarray("agents", centroid) else { return };
    refused(&copy, &["agents/.zarray", "field `centroid` has shape [3], expected [2]"]);
    let labels = |z: &mut serde_json::Value| z["dtype"][5] = serde_json::json!(["label_probabilities", "<f4", [16]]);
    let Some((_tmp, copy)) = with_zarray("agents", labels) else { return };
    refused(&copy, &["field `label_probabilities` has shape [16], expected [17]"]);
}

#[test]
fn a_map_without_its_meta_json_names_the_missing_file() {
    let Some(dir) = sample() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("dataset");
    copy_dir(dir.parent().unwrap(), &root);
    std::fs::remove_file(root.join("meta.json")).unwrap();
    let err = read_scenes(&root.join("single_scene.zarr"), |_| Ok(())).unwrap_err().to_string();
    assert!(err.contains(&root.join("meta.json").display().to_string()) && err.contains("semantic_map.pb"), "{err}");
}
