//! Runs bench's closed loop with this crate's `cruise-control` next to bench's own planners:
//! `cargo run -p rust-planner-example -- --count 10 --out runs/cruise`.

use anyhow::{bail, Context, Result};
use scenarios::generated::Split;
use scenarios::SceneSet;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let Some(out) = flag("--out") else { bail!("usage: rust-planner-example [--count N] [--planners LIST] --out DIR") };
    let count: usize = flag("--count").map(|c| c.parse()).transpose().context("--count")?.unwrap_or(100);
    let registry = rust_planner_example::registry();
    let names =
        registry.expand(&flag("--planners").unwrap_or_else(|| format!("idm,{}", rust_planner_example::NAME)))?;
    let scenes = SceneSet::generated(Split::Heldout, Some(count)).load_all()?;
    let spec = harness::experiment::RunSpec {
        command: args.clone(),
        ..harness::experiment::RunSpec::new(std::path::Path::new(&out), "heldout", &scenes, &names, &[0])
    };
    harness::experiment::run(&spec, &|n| registry.create(n), |_, _, _| {}, |_| {})?;
    for path in reports::report(spec.dir)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}
