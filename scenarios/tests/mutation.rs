//! Seeded mutation sweeps of the scene readers: each reader is given at least 1,000 damaged
//! copies of a valid input (bits flipped, bytes set to edge values, ranges cut, repeated or cut
//! short) and must answer each with an error or a valid result: never a panic, never a hang.
//!
//! The inputs: an MCAP scene store written here (always), and the real samples in
//! `../shared/data` (Lyft zarr chunks and `.zarray` files, Waymo `Scenario` records re-framed
//! with valid CRCs so the decoder itself is reached, Argoverse 2 parquet and map JSON), skipped
//! with a message where that folder is absent. The sweeps are deterministic (a fixed seed per
//! reader), so a failure names a case that reproduces.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use scenarios::rng::Rng;
use scenarios::{Scene, SceneError};

mod common;

/// Cases per reader.
const CASES: usize = 1000;
/// Longest a whole sweep may take before it counts as a hang.
const SWEEP_LIMIT: Duration = Duration::from_secs(600);

/// One damaged copy of `input`: one to four edits chosen by `rng`.
fn mutate(input: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut out = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        if out.is_empty() {
            out.push(rng.next_u64() as u8);
            continue;
        }
        let at = rng.below(out.len());
        match rng.below(6) {
            0 => out[at] ^= 1 << rng.below(8),
            1 => out[at] = [0x00, 0xff, 0x7f, 0x80, 0x01, b'-', b'9'][rng.below(7)],
            2 => {
                // A little-endian length or offset set to an edge value.
                let edge: u64 = [0, 1, u32::MAX as u64, i32::MAX as u64, 1 << 62, u64::MAX][rng.below(6)];
                for (k, b) in edge.to_le_bytes().iter().take(4 + 4 * rng.below(2)).enumerate() {
                    if let Some(x) = out.get_mut(at + k) {
                        *x = *b;
                    }
                }
            }
            3 => out.truncate(at),
            4 => {
                let end = (at + 1 + rng.below(64)).min(out.len());
                out.drain(at..end);
            }
            _ => {
                let end = (at + 1 + rng.below(64)).min(out.len());
                let piece = out[at..end].to_vec();
                out.splice(at..at, piece);
            }
        }
    }
    out
}

/// Panics seen by the hook (every sweep runs its reader under `catch_unwind`; the hook keeps the
/// thousand expected messages of a failing sweep from flooding the output).
static PANICS: AtomicUsize = AtomicUsize::new(0);

fn quiet_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::panic::set_hook(Box::new(|info| {
            if PANICS.fetch_add(1, Ordering::SeqCst) < 3 {
                eprintln!("panic in a reader: {info}");
            }
        }))
    });
}

/// Outcome counts of a sweep.
#[derive(Debug, Default)]
struct Tally {
    errors: usize,
    valid: usize,
    panics: Vec<usize>,
}

/// Runs `case(k)` for k in 0..cases on a worker thread, each under `catch_unwind`; fails on a
/// panic, or when the whole sweep runs past [`SWEEP_LIMIT`] (a hang).
fn sweep(name: &str, cases: usize, case: impl Fn(usize) -> Result<(), String> + Send + 'static) -> Tally {
    quiet_panics();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut t = Tally::default();
        for k in 0..cases {
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| case(k))) {
                Ok(Ok(())) => t.valid += 1,
                Ok(Err(_)) => t.errors += 1,
                Err(_) => t.panics.push(k),
            }
        }
        let _ = tx.send(t);
    });
    let t = rx.recv_timeout(SWEEP_LIMIT).unwrap_or_else(|_| panic!("{name}: the sweep hung (over {SWEEP_LIMIT:?})"));
    eprintln!("{name}: {cases} cases, {} errors, {} valid results, {} panics", t.errors, t.valid, t.panics.len());
    assert!(t.panics.is_empty(), "{name}: cases {:?} panicked", t.panics);
    assert_eq!(t.errors + t.valid, cases);
    t
}

fn collect(
    read: impl FnOnce(&Path, &mut dyn FnMut(Scene) -> Result<(), SceneError>) -> Result<usize, SceneError>,
    path: &Path,
) -> Result<Vec<Scene>, String> {
    common::collect(read, path).map_err(|e| e.to_string())
}

/// Copies the folder `from` into `to` (files and sub-folders), writable.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &target);
        } else {
            std::fs::write(&target, std::fs::read(e.path()).unwrap()).unwrap();
        }
    }
}

/// A sweep over the files `targets` of a writable copy of the folder `sample`: case k damages one
/// of them (chosen by the case's own seed), runs `read` on the copy, and puts the file back.
fn file_sweep(
    name: &str,
    seed: u64,
    sample: &Path,
    targets: Vec<PathBuf>,
    read: impl Fn(&Path) -> Result<(), String> + Send + 'static,
) -> Tally {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("copy");
    copy_tree(sample, &root);
    let originals: Vec<Vec<u8>> = targets.iter().map(|t| std::fs::read(root.join(t)).unwrap()).collect();
    sweep(name, CASES, move |k| {
        let _copy_lives_as_long_as_the_sweep = &dir;
        let mut rng = Rng::new(scenarios::rng::mix_seed(&[seed, k as u64]));
        let which = rng.below(targets.len());
        let path = root.join(&targets[which]);
        std::fs::write(&path, mutate(&originals[which], &mut rng)).unwrap();
        let result = read(&root);
        std::fs::write(&path, &originals[which]).unwrap();
        result
    })
}

#[test]
fn mutated_scene_stores_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("two.mcap");
    let scenes: Vec<Scene> =
        (0..2).map(|i| scenarios::generated::generate(scenarios::generated::Split::Heldout, i).unwrap()).collect();
    scenarios::store::write_scenes(&path, &scenes).unwrap();
    let original = std::fs::read(&path).unwrap();
    assert_eq!(scenarios::store::read_all(&path).unwrap().len(), 2);
    let damaged = dir.path().join("damaged.mcap");
    let t = sweep("MCAP scene store", CASES, move |k| {
        let mut rng = Rng::new(scenarios::rng::mix_seed(&[11, k as u64]));
        std::fs::write(&damaged, mutate(&original, &mut rng)).unwrap();
        scenarios::store::count_scenes(&damaged).map_err(|e| e.to_string())?;
        scenarios::store::read_all(&damaged).map(|_| ()).map_err(|e| e.to_string())
    });
    assert!(t.errors > CASES / 2, "most damage is detected: {t:?}");
}

#[test]
fn mutated_lyft_zarr_files_never_panic() {
    let Some(sample) = common::shared_data("l5kit-sample") else { return };
    let mut targets = Vec::new();
    for array in ["scenes", "frames", "agents", "traffic_light_faces"] {
        targets.push(PathBuf::from(format!("single_scene.zarr/{array}/.zarray")));
        targets.push(PathBuf::from(format!("single_scene.zarr/{array}/0")));
    }
    targets.push(PathBuf::from("single_scene.zarr/.zattrs"));
    targets.push(PathBuf::from("meta.json"));
    file_sweep("Lyft zarr", 12, &sample, targets, |root| {
        let zarr = root.join("single_scene.zarr");
        collect(|p, v| scenarios::lyft::read_scenes(p, v), &zarr).map(|_| ())
    });
}

#[test]
fn mutated_waymo_records_never_panic() {
    let Some(file) = common::shared_data("waymo-motion/motion_data_one_scenario.tfrecord") else { return };
    let bytes = std::fs::read(&file).unwrap();
    // The one record's payload (after the u64 length and its u32 CRC, before the payload CRC).
    let len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let payload = bytes[12..12 + len].to_vec();
    let dir = tempfile::tempdir().unwrap();
    let damaged = dir.path().join("damaged.tfrecord");
    let raw = dir.path().join("raw.tfrecord");
    sweep("Waymo records", CASES, move |k| {
        let mut rng = Rng::new(scenarios::rng::mix_seed(&[13, k as u64]));
        // Three in four cases damage the Scenario itself and frame it with valid CRCs, so the
        // protobuf decoder and the converter see it; the rest damage the framing.
        if k % 4 != 0 {
            std::fs::write(&damaged, scenarios::waymo::tfrecord::frame(&mutate(&payload, &mut rng))).unwrap();
            collect(|p, v| scenarios::waymo::read_scenes(p, v), &damaged).map(|_| ())
        } else {
            std::fs::write(&raw, mutate(&bytes, &mut rng)).unwrap();
            collect(|p, v| scenarios::waymo::read_scenes(p, v), &raw).map(|_| ())
        }
    });
}

#[test]
fn mutated_av2_parquet_and_map_json_never_panic() {
    let Some(sample) = common::shared_data("av2-forecasting") else { return };
    let id = "0a1e6f0a-1817-4a98-b02e-db8c9327d151";
    let targets = vec![
        PathBuf::from(format!("{id}/scenario_{id}.parquet")),
        PathBuf::from(format!("{id}/log_map_archive_{id}.json")),
    ];
    file_sweep("Argoverse 2", 14, &sample, targets, |root| {
        collect(|p, v| scenarios::av2::read_scenes(p, v), root).map(|_| ())
    });
}
