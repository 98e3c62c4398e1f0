//! Helpers shared by the tests on the real sample logs in `../shared/data`.

use std::path::{Path, PathBuf};

use scenarios::{Scene, SceneError};

/// `../shared/data/{relative}` when it exists; else `None`, after saying the test is skipped
/// (the shared test data is not part of a clone).
pub fn shared_data(relative: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data").join(relative);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipping: {} is absent (the shared test data is not part of a clone)", p.display());
        None
    }
}

/// Every scene `read_scenes` hands out, collected.
pub fn collect(
    read_scenes: impl FnOnce(&Path, &mut dyn FnMut(Scene) -> Result<(), SceneError>) -> Result<usize, SceneError>,
    path: &Path,
) -> Result<Vec<Scene>, SceneError> {
    let mut scenes = Vec::new();
    read_scenes(path, &mut |s| {
        scenes.push(s);
        Ok(())
    })?;
    Ok(scenes)
}
