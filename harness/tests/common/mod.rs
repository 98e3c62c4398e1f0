//! Helpers shared by the harness's integration tests.

use harness::experiment::RunSpec;
use scenarios::Scene;

/// A one-seed run of `names` over `scenes` into `dir`, with the default simulator.
pub fn one_seed_spec<'a>(dir: &'a std::path::Path, scenes: &'a [Scene], names: &'a [String]) -> RunSpec<'a> {
    RunSpec::new(dir, "test", scenes, names, &[0])
}
