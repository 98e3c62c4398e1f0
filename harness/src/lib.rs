//! # harness — the closed-loop simulator of bench
//!
//! One simulator, identical for every planner: the ego moves by a clipped unicycle
//! ([`kinematics`]), other agents replay their logs or react ([`agents`]), collisions are typed as l5kit types them
//! ([`collision`]), and [`metrics`] scores each frame and scene. Planners stay behind the
//! [`Planner`] trait and see scenes only through [`EgoView`]. The [`runner`] steps a batch of
//! scenes in lockstep; [`results`] writes each (planner, seed) unit as parquet and [`summary`]
//! turns units into the mean ± std over seeds of `summary.json`.
//!
//! ```
//! use harness::{metrics, kinematics::EgoPose};
//! let scene = scenarios::generated::generate(scenarios::generated::Split::Heldout, 0).unwrap();
//! let (_, m) = metrics::score(&scene, &metrics::logged_poses(&scene));
//! assert_eq!(m.ade_m, 0.0);
//! assert_eq!(m.failure(), 0);
//! ```

pub mod agents;
pub mod collision;
pub mod experiment;
pub mod kinematics;
pub mod manifest;
pub mod metrics;
pub mod perf;
pub mod planner;
pub mod results;
pub mod reward;
pub mod runner;
pub mod score;
pub mod shard;
pub mod summary;

pub use planner::{EgoView, Plan, Planner, PlannerError, SceneInfo};
