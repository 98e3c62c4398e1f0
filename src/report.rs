//! `bench report`, `bench replay` and `bench merge`: reading finished runs.

use std::path::Path;

use anyhow::{bail, Context, Result};

use crate::cli::{MergeArgs, ReplayArgs};

/// The report of `bench run` and `bench merge`: the default options.
pub fn report(dir: &Path) -> Result<()> {
    report_with(dir, &reports::ReportOptions::default())
}

/// `bench report DIR`, also the last step of `bench run`: lists what it wrote.
pub fn report_with(dir: &Path, options: &reports::ReportOptions) -> Result<()> {
    let wrote = reports::report_with(dir, options).with_context(|| format!("reporting {}", dir.display()))?;
    for path in wrote {
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// `bench merge`: the shards of a run into one directory, then its report.
pub fn merge(a: MergeArgs) -> Result<()> {
    harness::experiment::merge(&a.dirs, &a.out, std::env::args().collect())
        .with_context(|| format!("merging into {}", a.out.display()))?;
    report(&a.out)
}

/// `bench replay`: the worst units as a Rerun recording (with the `replay` feature), stills and
/// MCAP.
pub fn replay(a: ReplayArgs) -> Result<()> {
    if a.spawn && !cfg!(feature = "replay") {
        bail!(
            "--spawn opens the Rerun recording, and this bench was built without the `replay` feature; build it with \
             `cargo build --features replay` (a default feature), or use --mcap for Foxglove"
        );
    }
    let (units, wrote) = reports::replay(&a.dir, a.worst, a.mcap.as_deref())
        .with_context(|| format!("replaying the worst units of {}", a.dir.display()))?;
    for u in &units {
        println!(
            "{:>3}. {} seed {} scene {} ({}): {} failure events, {} colliding frames, D2R max {:.2} m",
            u.rank, u.planner, u.seed, u.scene_index, u.scene_id, u.failure_events, u.collision_frames, u.d2r_max_m
        );
    }
    for path in &wrote {
        println!("wrote {}", path.display());
    }
    if !cfg!(feature = "replay") {
        println!("no Rerun recording: this bench was built without the `replay` feature");
    }
    if a.spawn {
        let rrd = &wrote[0];
        match std::process::Command::new("rerun").arg(rrd).spawn() {
            Ok(_) => println!("opened {} in the Rerun viewer", rrd.display()),
            Err(e) => bail!(
                "could not start the Rerun viewer (`rerun`): {e}; install it with `pip install rerun-sdk==0.36.3`, \
                 or open {} later",
                rrd.display()
            ),
        }
    }
    Ok(())
}
