//! # scenarios — the scene model of bench and where scenes come from
//!
//! Every source of driving scenes converts into one model ([`Scene`], [`Frame`], [`Map`]):
//! the embedded generated urban world ([`generated`]), Lyft Level 5 zarr datasets ([`lyft`]),
//! Waymo Open Motion TFRecords ([`waymo`]), Argoverse 2 scenario folders ([`av2`]), and scene
//! sets stored as MCAP ([`store`]). [`SceneSet`] names a set on the command line (`heldout`, `train`, or a file)
//! and streams its scenes in order; [`stats`] describes a set (the numbers `bench scenes stats`
//! prints) and computes its content hash.
//!
//! Nothing here knows planners or the simulator exist: `harness` builds on this crate.
//!
//! ```
//! use scenarios::{generated::Split, SceneSet};
//! let set = SceneSet::generated(Split::Heldout, Some(2));
//! let scenes = set.load_all().unwrap();
//! assert_eq!(scenes.len(), 2);
//! let ego = &scenes[0].frames[0].ego;
//! let lanes = scenes[0].map.nearest_lanes(ego.position, 35.0, 30);
//! assert!(!lanes.is_empty());
//! ```

pub mod atomic;
pub mod av2;
pub mod columns;
pub mod digest;
pub mod generated;
pub mod geometry;
pub mod lyft;
pub mod map;
pub mod model;
pub mod parquet;
pub mod right_of_way;
pub mod rng;
pub mod route;
pub mod set;
mod spatial;
pub mod stats;
pub mod store;
pub mod tracks;
pub mod waymo;

use std::path::PathBuf;

pub use geometry::{OrientedBox, Point};
pub use map::{
    Crosswalk, DrivableHint, Lane, LaneId, LanePoint, Map, MapData, Neighbourhood, StopLine, TrafficControl,
};
pub use model::{AgentKind, AgentState, EgoState, Extent, Frame, LaneLight, LightState, Scene, SceneOrigin};
pub use set::SceneSet;

/// Errors of this crate. Each names the file and the record where there is one.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// An MCAP scene file is damaged or not a bench scene file.
    #[error("{path}: {what}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where in the file.
        what: String,
    },
    /// A scene index past the end of its set.
    #[error("scene index {index} is outside {set} ({count} scenes)")]
    NoSuchScene {
        /// The set's name.
        set: String,
        /// The index asked for.
        index: usize,
        /// Scenes in the set.
        count: usize,
    },
    /// A scene set named on a command line that names none.
    #[error("scene set `{name}`: {reason}")]
    BadName {
        /// The name given.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The generator could not make a scene.
    #[error("generated scene {split}/{index}: {reason}")]
    Generation {
        /// Split name.
        split: String,
        /// Scene index.
        index: u64,
        /// Why.
        reason: String,
    },
}
