//! Helpers shared by the harness's integration tests.

use harness::experiment::RunSpec;
use harness::runner::SimConfig;
use harness::shard::DEFAULT_SCENE_BLOCK;
use scenarios::Scene;

/// A one-seed run of `names` over `scenes` into `dir`, with the default simulator.
pub fn one_seed_spec<'a>(dir: &'a std::path::Path, scenes: &'a [Scene], names: &'a [String]) -> RunSpec<'a> {
    RunSpec {
        dir,
        set_name: "test".into(),
        set_hash: "h".into(),
        scenes,
        planners: names,
        seeds: &[0],
        config: SimConfig::default(),
        command: vec![],
        scene_block: DEFAULT_SCENE_BLOCK,
        shard: None,
        checkpoints: serde_json::Value::Null,
    }
}
