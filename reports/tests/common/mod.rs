//! A real run of the three baselines for the report and replay tests.

use std::path::Path;

use harness::experiment::{run, RunSpec};
use harness::runner::SimConfig;
use scenarios::generated::Split;
use scenarios::SceneSet;
use serde_json::Value;

/// Runs the baselines on the first `scenes` held-out scenes with `seeds` into `dir`; returns
/// its `summary.json`.
pub fn run_baselines(dir: &Path, scenes: usize, seeds: &[u64]) -> Value {
    let scenes = SceneSet::generated(Split::Heldout, Some(scenes)).load_all().unwrap();
    let names = planners::expand("baselines").unwrap();
    let spec = RunSpec {
        dir,
        set_name: "heldout".into(),
        set_hash: scenarios::stats::set_hash(&scenes),
        scenes: &scenes,
        planners: &names,
        seeds,
        config: SimConfig::default(),
        command: vec!["test".into()],
        scene_block: harness::shard::DEFAULT_SCENE_BLOCK,
        shard: None,
        checkpoints: serde_json::Value::Null,
    };
    run(&spec, &|n| planners::create(n), |_, _, _| {}, |_| {}).unwrap().expect("every unit ran")
}
