//! The generated urban world: the embedded default scene set, made on the spot, no download.
//!
//! A scene is a pure function of (generator version, split, index): the index picks a map seed
//! (held-out and train map seeds are disjoint by construction) and a traffic seed; the network
//! is built, traffic is simulated for a warm-up and then recorded at 10 Hz for 248 frames, and
//! one of the simulated car drivers (one whose log never touches anyone and never brakes or
//! accelerates harder than 4 m/s²) becomes the ego. Agents are recorded within 50 m of the ego,
//! as a perception stack would see them.
//!
//! ```
//! use scenarios::generated::{generate, Split};
//! let scene = generate(Split::Heldout, 3).unwrap();
//! assert_eq!(scene.frames.len(), 248);
//! ```

mod network;
mod record;
mod traffic;

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::model::Scene;
use crate::SceneError;

/// Version of the generator. Any change to what it produces for some (split, index) must bump
/// it: set hashes, caches and trained checkpoints are keyed by it.
pub const GENERATOR_VERSION: u32 = 1;
/// Number of held-out scenes.
pub const HELDOUT_SCENES: usize = 100;
/// Default number of training scenes.
pub const TRAIN_SCENES: usize = 16_000;
/// Frames per scene.
pub const FRAMES_PER_SCENE: usize = 248;
/// Radius around the ego within which agents are recorded, m.
pub const PERCEPTION_RADIUS_M: f64 = 50.0;

/// A split of the generated world.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Scenes for training learned planners.
    Train,
    /// The 100 evaluation scenes; their maps never appear in `Train`.
    Heldout,
}

impl Split {
    /// The split's name, as used on the command line and in scene ids.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Heldout => "heldout",
        }
    }
    /// The default number of scenes.
    pub fn default_count(self) -> usize {
        match self {
            Split::Train => TRAIN_SCENES,
            Split::Heldout => HELDOUT_SCENES,
        }
    }
    /// Map seed of scene `index`: train seeds are below 2⁴⁰, held-out seeds above, so the two
    /// splits never share a map.
    pub fn map_seed(self, index: u64) -> u64 {
        match self {
            Split::Train => index,
            Split::Heldout => (1 << 40) + index,
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Split {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "train" => Ok(Split::Train),
            "heldout" | "held-out" => Ok(Split::Heldout),
            other => Err(format!("unknown split `{other}` (expected `train` or `heldout`)")),
        }
    }
}

/// Generates scene `index` of `split`.
pub fn generate(split: Split, index: u64) -> Result<Scene, SceneError> {
    record::generate_scene(split, index)
}

/// What the generator knows about a scene beyond its log: used to check the generator itself.
pub use record::GenerationReport;

/// Generates a scene and reports how it was made (attempts, ego choice, agent-agent overlaps).
pub fn generate_with_report(split: Split, index: u64) -> Result<(Scene, GenerationReport), SceneError> {
    record::generate_scene_with_report(split, index)
}
