//! Real runs on held-out scenes for the report and replay tests.

use std::path::Path;

use harness::experiment::{run, PlannerFactory, RunSpec};
use scenarios::generated::Split;
use scenarios::SceneSet;
use serde_json::Value;

/// Runs the baselines on the first `scenes` held-out scenes with `seeds` into `dir`; returns
/// its `summary.json`.
#[allow(dead_code)] // not every test file uses it
pub fn run_baselines(dir: &Path, scenes: usize, seeds: &[u64]) -> Value {
    run_heldout(dir, scenes, seeds, &planners::expand("baselines").unwrap(), &|n| planners::create(n))
}

/// Runs `names`, built by `make`, on the first `scenes` held-out scenes with `seeds` into `dir`;
/// returns its `summary.json`.
pub fn run_heldout(dir: &Path, scenes: usize, seeds: &[u64], names: &[String], make: PlannerFactory<'_>) -> Value {
    let scenes = SceneSet::generated(Split::Heldout, Some(scenes)).load_all().unwrap();
    let spec = RunSpec { command: vec!["test".into()], ..RunSpec::new(dir, "heldout", &scenes, names, seeds) };
    serde_json::to_value(run(&spec, make, |_, _, _| {}, |_| {}).unwrap().expect("every unit ran")).unwrap()
}

/// Holds the files `names` of the run in `dir` to `tests/golden/`; `BLESS=1` rewrites them.
#[allow(dead_code)] // not every test file uses it
pub fn assert_golden(dir: &Path, names: &[&str]) {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    for name in names {
        let got = std::fs::read_to_string(dir.join(name)).unwrap();
        let path = golden.join(name);
        if std::env::var_os("BLESS").is_some() {
            std::fs::write(&path, &got).unwrap();
        }
        let want = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(got == want, "{name} differs from {} (BLESS=1 rewrites it):\n{got}", path.display());
    }
}
