//! The MCAP scene store and scene sets: round trips, damaged files, the on-disk cache.

use std::io::Write;

use scenarios::generated::{generate, Split};
use scenarios::stats::set_stats;
use scenarios::store::{count_scenes, read_all, write_scenes};
use scenarios::{SceneError, SceneSet};

#[test]
fn mcap_round_trip_gives_equal_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("three.mcap");
    let scenes: Vec<_> = (0..3).map(|i| generate(Split::Heldout, i).unwrap()).collect();
    assert_eq!(write_scenes(&path, &scenes).unwrap(), 3);
    assert_eq!(count_scenes(&path).unwrap(), 3);
    let back = read_all(&path).unwrap();
    assert_eq!(back, scenes);
    // Derived indexes are rebuilt on load.
    let p = back[0].frames[0].ego.position;
    assert_eq!(back[0].map.nearest_lanes(p, 30.0, 5), scenes[0].map.nearest_lanes(p, 30.0, 5));
    // One scene by index, from the file or the generator.
    assert_eq!(SceneSet::file(&path).scene(1).unwrap(), scenes[1]);
    assert_eq!(SceneSet::generated(Split::Heldout, Some(3)).scene(2).unwrap(), scenes[2]);
    assert!(matches!(SceneSet::file(&path).scene(3), Err(SceneError::NoSuchScene { index: 3, count: 3, .. })));
    // Stats of the stored set equal those of the generated set.
    let a = set_stats(&SceneSet::file(&path), |_| {}).unwrap();
    let b = set_stats(&SceneSet::generated(Split::Heldout, Some(3)), |_| {}).unwrap();
    assert_eq!(a.set_hash, b.set_hash);
    assert_eq!(a.agents_per_frame_mean, b.agents_per_frame_mean);
}

#[test]
fn scenes_sharing_a_map_store_it_once() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("shared.mcap");
    let a = generate(Split::Heldout, 0).unwrap();
    let mut b = a.clone();
    b.id = "copy".into();
    b.frames.truncate(10);
    write_scenes(&path, [&a, &b]).unwrap();
    let one = dir.path().join("one.mcap");
    write_scenes(&one, [&a]).unwrap();
    let (both, single) = (std::fs::metadata(&path).unwrap().len(), std::fs::metadata(&one).unwrap().len());
    assert!(both < single + single / 5, "map written twice? {both} vs {single} bytes");
    let back = read_all(&path).unwrap();
    assert!(std::sync::Arc::ptr_eq(&back[0].map, &back[1].map));
    assert_eq!(back[1].frames.len(), 10);
}

fn expect_corrupt(path: &std::path::Path, needle: &str) {
    let err = read_all(path).expect_err("a damaged file must not load");
    let msg = err.to_string();
    assert!(matches!(err, SceneError::Corrupt { .. }), "{msg}");
    assert!(msg.contains(&path.display().to_string()), "error does not name the file: {msg}");
    assert!(msg.contains(needle), "error `{msg}` does not say `{needle}`");
}

#[test]
fn damaged_files_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    let scenes: Vec<_> = (0..2).map(|i| generate(Split::Heldout, i).unwrap()).collect();
    write_scenes(&good, &scenes).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 40, 20] {
        let p = dir.path().join(format!("cut{cut}.mcap"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        expect_corrupt(&p, "truncated");
    }
    let p = dir.path().join("noise.mcap");
    std::fs::File::create(&p).unwrap().write_all(b"this is not an mcap file at all").unwrap();
    expect_corrupt(&p, "not an MCAP file");
    let mut flipped = bytes.clone();
    let mid = flipped.len() / 3;
    for b in &mut flipped[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let p = dir.path().join("flipped.mcap");
    std::fs::write(&p, &flipped).unwrap();
    assert!(read_all(&p).is_err(), "a file with damaged bytes must not load");
    let missing = dir.path().join("missing.mcap");
    let err = read_all(&missing).unwrap_err().to_string();
    assert!(err.contains("missing.mcap"), "{err}");
}

#[test]
fn cached_train_scenes_are_read_back_not_regenerated() {
    let dir = tempfile::tempdir().unwrap();
    let set = SceneSet::generated(Split::Train, Some(3)).with_cache(dir.path().to_path_buf());
    let first = set.load_all().unwrap();
    let file = scenarios::set::cache_file(dir.path(), Split::Train, 0, 3);
    assert!(file.exists());
    let written = std::fs::metadata(&file).unwrap().modified().unwrap();
    let second = set.load_all().unwrap();
    assert_eq!(first, second);
    assert_eq!(std::fs::metadata(&file).unwrap().modified().unwrap(), written, "cache file was rewritten");
    // A damaged cache block is regenerated rather than trusted.
    std::fs::write(&file, b"garbage").unwrap();
    assert_eq!(set.load_all().unwrap(), first);
    assert_eq!(read_all(&file).unwrap(), first);
}

#[test]
fn held_out_scenes_under_a_train_block_name_are_never_taken_for_training() {
    let dir = tempfile::tempdir().unwrap();
    let file = scenarios::set::cache_file(dir.path(), Split::Train, 0, 2);
    // Two held-out scenes written where the first two train scenes are cached: the count is right.
    let heldout = SceneSet::generated(Split::Heldout, Some(2)).load_all().unwrap();
    scenarios::store::write_scenes(&file, &heldout).unwrap();
    let train = SceneSet::generated(Split::Train, Some(2)).with_cache(dir.path().to_path_buf()).load_all().unwrap();
    assert_eq!(train, SceneSet::generated(Split::Train, Some(2)).load_all().unwrap(), "regenerated, not trusted");
    assert_ne!(train, heldout);
    assert_eq!(read_all(&file).unwrap(), train, "the block was rewritten with the right scenes");
}
