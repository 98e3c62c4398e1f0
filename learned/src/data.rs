//! The scenes a profile trains and validates on.
//!
//! The training scenes are held whole when they fit the profile's window
//! ([`Profile::resident_scenes`]); a larger split (the `paper` profile's 16,000 scenes, several GB)
//! is streamed: cut into consecutive windows of that many scenes, each loaded (generated, or read
//! from the cache) when training reaches it and dropped when training moves on, so the split is
//! never in memory whole. Training steps are shared evenly among the windows, in order.

use std::borrow::Cow;
use std::path::Path;

use scenarios::generated::Split;
use scenarios::{Scene, SceneSet};

use crate::profile::Profile;
use crate::TrainError;

/// The training scenes of a profile: resident, or streamed window by window.
pub struct TrainScenes {
    /// The generated train split, training and validation scenes both (as cached).
    set: SceneSet,
    /// Training scenes: the first `count` of the split.
    count: usize,
    /// Scenes per window.
    window: usize,
    /// All of them, when they fit one window.
    resident: Option<Vec<Scene>>,
}

impl TrainScenes {
    /// Number of training scenes.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Number of windows (1 when the scenes are resident).
    pub fn windows(&self) -> usize {
        self.count.div_ceil(self.window).max(1)
    }

    /// Whether windows are loaded one at a time.
    pub fn is_streamed(&self) -> bool {
        self.resident.is_none()
    }

    /// The window that training step `step` of `steps` uses.
    pub fn window_at(&self, step: usize, steps: usize) -> usize {
        (step * self.windows() / steps.max(1)).min(self.windows() - 1)
    }

    /// The scenes of window `k`: borrowed when resident, loaded now when streamed.
    pub fn window(&self, k: usize) -> Result<Cow<'_, [Scene]>, TrainError> {
        if let Some(all) = &self.resident {
            return Ok(Cow::Borrowed(all));
        }
        let start = k * self.window;
        let end = (start + self.window).min(self.count);
        let scenes = self.set.load_range(start, end).map_err(|e| TrainError::Data(e.to_string()))?;
        tracing::info!("training window {} of {}: scenes {start}..{end} loaded", k + 1, self.windows());
        Ok(Cow::Owned(scenes))
    }
}

/// The training and validation scenes of a profile: the first `train_scenes` of the generated
/// `train` split, then the next `val_scenes` (cached under `cache` when given).
pub struct TrainingData {
    /// Training scenes.
    pub train: TrainScenes,
    /// Validation scenes (training distribution, never the held-out set).
    pub val: Vec<Scene>,
    /// The description written into manifests, e.g. `generated:train[0..800]`.
    pub description: String,
    /// Content hash of the training scenes.
    pub hash: String,
}

/// The description of a profile's training data (what a checkpoint must have been trained on).
pub fn data_description(profile: &Profile) -> String {
    format!("generated:train[0..{}]", profile.train_scenes)
}

/// Loads (generating, or reading from `cache`) the scenes `profile` trains and validates on.
/// Streamed training scenes are gone through once, a window at a time, for their content hash.
pub fn training_data(profile: &Profile, cache: Option<&Path>) -> Result<TrainingData, TrainError> {
    let n = profile.train_scenes + profile.val_scenes;
    let mut set = SceneSet::generated(Split::Train, Some(n));
    if let Some(dir) = cache {
        set = set.with_cache(dir.to_path_buf());
    }
    let data_err = |e: scenarios::SceneError| TrainError::Data(e.to_string());
    let window = profile.resident_scenes.max(1);
    let count = profile.train_scenes;
    let short = |have: usize| TrainError::Data(format!("the train split has {have} scenes, the profile needs {n}"));
    if count <= window {
        // Resident: training and validation scenes in one read, split.
        let mut all = set.load_range(0, n).map_err(data_err)?;
        if all.len() < n {
            return Err(short(all.len()));
        }
        let val = all.split_off(count);
        let hash = scenarios::stats::set_hash(&all);
        let train = TrainScenes { set, count, window, resident: Some(all) };
        return Ok(TrainingData { train, val, description: data_description(profile), hash });
    }
    let val = set.load_range(count, n).map_err(data_err)?;
    if val.len() < profile.val_scenes {
        return Err(short(count + val.len()));
    }
    let train = TrainScenes { set, count, window, resident: None };
    let mut hashes = Vec::with_capacity(count);
    for k in 0..train.windows() {
        hashes.extend(scenarios::stats::scene_hashes(&train.window(k)?));
    }
    if hashes.len() < count {
        return Err(short(hashes.len()));
    }
    let hash = scenarios::stats::fold_hashes(&hashes);
    Ok(TrainingData { train, val, description: data_description(profile), hash })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streamed_windows_hold_the_resident_scenes_and_hash_the_same() {
        let whole_profile = Profile::named("smoke").unwrap();
        let whole = training_data(&whole_profile, None).unwrap();
        let mut p = whole_profile.clone();
        p.resident_scenes = 3;
        let streamed = training_data(&p, None).unwrap();
        assert!(!whole.train.is_streamed() && streamed.train.is_streamed());
        assert_eq!((whole.train.windows(), streamed.train.windows()), (1, 2));
        assert_eq!(streamed.hash, whole.hash);
        assert_eq!(streamed.val, whole.val);
        let windows: Vec<Vec<Scene>> = (0..2).map(|k| streamed.train.window(k).unwrap().into_owned()).collect();
        assert_eq!(windows.iter().map(Vec::len).collect::<Vec<_>>(), [3, 1], "no window holds more than 3");
        assert_eq!(windows.concat(), *whole.train.window(0).unwrap());
        // Steps go to the windows evenly, in order.
        let at: Vec<usize> = (0..10).map(|s| streamed.train.window_at(s, 10)).collect();
        assert_eq!(at, [0, 0, 0, 0, 0, 1, 1, 1, 1, 1]);
        assert_ne!(p.config_hash(crate::Method::BcPerturb), whole_profile.config_hash(crate::Method::BcPerturb));
    }
}
