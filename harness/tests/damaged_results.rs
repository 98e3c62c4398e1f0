//! Damaged result files: a seeded mutation sweep of the unit parquet reader (an error or valid
//! rows, never a panic), and a run directory whose files were changed after they were written
//! (a flipped bit is caught by the checksum the manifest recorded: a block is run again, a unit is
//! refused by the summary and the reports).

mod common;
use common::one_seed_spec as spec;
use harness::experiment::{run, summarise_dir};
use harness::results::{block_files, read_parquet, read_scenes, unit_files};
use harness::shard::Block;
use harness::{EgoView, Plan, Planner, PlannerError, SceneInfo};
use scenarios::generated::{generate, Split};
use scenarios::rng::Rng;
use scenarios::Scene;

struct Coast;

impl Planner for Coast {
    fn name(&self) -> &str {
        "coast"
    }
    fn reset(&mut self, _: &[SceneInfo], _: u64) -> Result<(), PlannerError> {
        Ok(())
    }
    fn plan(&mut self, views: &[EgoView<'_>]) -> Result<Vec<Plan>, PlannerError> {
        Ok(views
            .iter()
            .map(|_| Plan::Action(harness::kinematics::Action { yaw_rate_radps: 0.01, accel_mps2: 0.2 }))
            .collect())
    }
}

fn make(_: &str) -> Result<Box<dyn Planner>, PlannerError> {
    Ok(Box::new(Coast))
}

fn flip_bit(path: &std::path::Path, at: usize) {
    let mut bytes = std::fs::read(path).unwrap();
    let i = at % bytes.len();
    bytes[i] ^= 0x10;
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn a_flipped_bit_in_a_result_file_is_caught_never_read_as_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let s: Vec<Scene> = (0..2).map(|i| generate(Split::Heldout, i).unwrap()).collect();
    let names = vec!["coast".to_string()];
    let first = run(&spec(dir.path(), &s, &names), &make, |_, _, _| {}, |_| {}).unwrap().unwrap();
    let (unit_scenes, _) = unit_files(dir.path(), "coast", 0);
    let clean = std::fs::read(&unit_scenes).unwrap();
    // A bit in the middle of the data pages: the file may still decode, to other numbers.
    flip_bit(&unit_scenes, clean.len() / 3);
    let err = summarise_dir(dir.path()).unwrap_err().to_string();
    assert!(err.contains("damaged") && err.contains("coast-seed0.scenes.parquet"), "{err}");
    // A damaged block is not resumed: it is run again, to the same numbers.
    let (block_scenes, _) = block_files(dir.path(), "coast", 0, Block { first: 0, end: 2 });
    flip_bit(&block_scenes, 100);
    let mut ran = false;
    let again = run(
        &spec(dir.path(), &s, &names),
        &make,
        |_, _, st| ran |= *st == harness::experiment::UnitStatus::Ran,
        |_| {},
    )
    .unwrap()
    .unwrap();
    assert!(ran, "the damaged block ran again");
    let json = |s: &harness::manifest::RunSummary| serde_json::to_string(&s.planners).unwrap();
    assert_eq!(json(&again), json(&first));
    assert_eq!(std::fs::read(&unit_scenes).unwrap(), clean, "the unit was assembled again, whole");
}

#[test]
fn mutated_unit_parquet_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let s: Vec<Scene> = (0..2).map(|i| generate(Split::Heldout, i).unwrap()).collect();
    let names = vec!["coast".to_string()];
    run(&spec(dir.path(), &s, &names), &make, |_, _, _| {}, |_| {}).unwrap().unwrap();
    let (scenes_file, frames_file) = unit_files(dir.path(), "coast", 0);
    let originals = [std::fs::read(&scenes_file).unwrap(), std::fs::read(&frames_file).unwrap()];
    let damaged = dir.path().join("damaged.parquet");
    let (mut errors, mut valid, mut panics) = (0, 0, Vec::new());
    let quiet = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for k in 0..1000u64 {
        let mut rng = Rng::new(scenarios::rng::mix_seed(&[21, k]));
        let which = (k % 2) as usize;
        let mut bytes = originals[which].clone();
        for _ in 0..1 + rng.below(3) {
            let at = rng.below(bytes.len());
            match rng.below(3) {
                0 => bytes[at] ^= 1 << rng.below(8),
                1 => bytes[at] = [0, 0xff, 0x7f, 0x80][rng.below(4)],
                _ => bytes.truncate(at.max(1)),
            }
        }
        std::fs::write(&damaged, &bytes).unwrap();
        let outcome = std::panic::catch_unwind(|| {
            if which == 0 {
                read_scenes(&damaged).map(|_| ()).map_err(|e| e.to_string())
            } else {
                read_parquet(&damaged).map(|_| ()).map_err(|e| e.to_string())
            }
        });
        match outcome {
            Ok(Ok(())) => valid += 1,
            Ok(Err(_)) => errors += 1,
            Err(_) => panics.push(k),
        }
    }
    std::panic::set_hook(quiet);
    eprintln!("unit parquet: 1000 cases, {errors} errors, {valid} valid results, {} panics", panics.len());
    assert!(panics.is_empty(), "cases {panics:?} panicked");
}
