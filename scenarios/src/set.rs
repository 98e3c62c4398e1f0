//! Scene sets by name: a split of the generated world or an MCAP file, streamed in order.
//!
//! Large sets (16,000 training scenes are several GB) are never held in memory whole: callers
//! get them block by block. Generated blocks are made in parallel with rayon; the order of the
//! scenes and their content never depend on the thread count. Generated training scenes can be
//! cached on disk as MCAP blocks, so the second use reads instead of simulating.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::generated::{self, Split, GENERATOR_VERSION};
use crate::model::{Scene, SceneOrigin};
use crate::{store, SceneError};

/// Scenes generated per block when nothing is cached.
const GENERATE_BLOCK: usize = 50;
/// Scenes per cache file.
pub const CACHE_BLOCK: usize = 250;

/// The formats of a real-log source `FORMAT:PATH` (`lyft` is another name of `l5kit`).
pub const SOURCE_FORMATS: [&str; 4] = ["l5kit", "lyft", "waymo", "av2"];

/// A scene source with its path made absolute (`l5kit:data/x` → `l5kit:/home/me/data/x`).
pub fn absolute_source(source: &str) -> Result<String, SceneError> {
    let absolute = |p: &str| -> Result<String, SceneError> {
        std::path::absolute(p)
            .map(|a| a.display().to_string())
            .map_err(|source| SceneError::Io { path: PathBuf::from(p), source })
    };
    match source.split_once(':') {
        Some((format, path)) if SOURCE_FORMATS.contains(&format) => Ok(format!("{format}:{}", absolute(path)?)),
        _ => absolute(source),
    }
}

/// A named set of scenes.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneSet {
    /// The first `count` scenes of a split of the generated world, cached under `cache` if set.
    Generated {
        /// Which split.
        split: Split,
        /// How many scenes, from index 0.
        count: usize,
        /// Folder for cached MCAP blocks.
        cache: Option<PathBuf>,
    },
    /// Every scene of an MCAP scene file.
    File(PathBuf),
    /// Every scene of a Lyft Level 5 (l5kit) zarr dataset.
    Lyft {
        /// The `.zarr` group.
        zarr: PathBuf,
        /// `semantic_map.pb` and `meta.json`, where not beside the zarr or in the dataset root.
        map: Option<(PathBuf, PathBuf)>,
    },
    /// Every scenario of a Waymo Open Motion TFRecord file, or of the TFRecord files in a folder.
    Waymo(PathBuf),
    /// Every Argoverse 2 scenario folder: the one named, or those inside the folder named.
    Av2(PathBuf),
}

/// The cache folder: `$BENCH_CACHE_DIR`, else `$XDG_CACHE_HOME/bench`, else `~/.cache/bench`.
pub fn default_cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("BENCH_CACHE_DIR") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("bench");
    }
    std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(std::env::temp_dir).join(".cache").join("bench")
}

impl SceneSet {
    /// A generated split with `count` scenes (the split's default when `None`), uncached.
    pub fn generated(split: Split, count: Option<usize>) -> Self {
        SceneSet::Generated { split, count: count.unwrap_or(split.default_count()), cache: None }
    }

    /// The same set, caching generated scenes under `dir`.
    pub fn with_cache(self, dir: PathBuf) -> Self {
        match self {
            SceneSet::Generated { split, count, .. } => SceneSet::Generated { split, count, cache: Some(dir) },
            other => other,
        }
    }

    /// The same l5kit set with its semantic map and `meta.json` named explicitly.
    pub fn with_lyft_map(self, semantic_map: PathBuf, meta_json: PathBuf) -> Self {
        match self {
            SceneSet::Lyft { zarr, .. } => SceneSet::Lyft { zarr, map: Some((semantic_map, meta_json)) },
            other => other,
        }
    }

    /// A set stored in an MCAP file.
    pub fn file(path: impl Into<PathBuf>) -> Self {
        SceneSet::File(path.into())
    }

    /// A set named by a source spec: `FORMAT:PATH` for real logs (`l5kit:DIR`, DIR being a `.zarr`
    /// or a folder holding one; `waymo:FILE` or `waymo:DIR` of TFRecords; `av2:DIR`, a scenario
    /// folder or a folder of them), else an MCAP scene file.
    pub fn from_source(spec: &str) -> Self {
        match spec.split_once(':') {
            Some(("l5kit" | "lyft", path)) => {
                SceneSet::Lyft { zarr: crate::lyft::zarr_dir(Path::new(path)), map: None }
            }
            Some(("waymo", path)) => SceneSet::Waymo(PathBuf::from(path)),
            Some(("av2", path)) => SceneSet::Av2(PathBuf::from(path)),
            _ => SceneSet::File(PathBuf::from(spec)),
        }
    }

    /// A scene set named on a command line: `heldout` or `train` (its first `count` scenes;
    /// train scenes cached under `cache` when given: they are worth keeping, the held-out set is
    /// made in a few seconds), else a source ([`SceneSet::from_source`]) with its path made
    /// absolute, so a run's manifest names the scenes wherever `bench report` is started from.
    pub fn named(name: &str, count: Option<usize>, cache: Option<PathBuf>) -> Result<Self, SceneError> {
        if let Ok(split) = name.parse::<Split>() {
            let s = SceneSet::generated(split, count);
            return Ok(match cache {
                Some(dir) if split == Split::Train => s.with_cache(dir),
                _ => s,
            });
        }
        if count.is_some() {
            return Err(SceneError::BadName {
                name: name.into(),
                reason: "--count applies to the generated sets (heldout, train) only".into(),
            });
        }
        Ok(SceneSet::from_source(&absolute_source(name)?))
    }

    /// A real log of format `format` (`l5kit`, `lyft`, `waymo` or `av2`) at `path`: the same
    /// set as the source `FORMAT:PATH`.
    pub fn with_format(format: &str, path: &Path) -> Result<Self, SceneError> {
        if !SOURCE_FORMATS.contains(&format) {
            return Err(SceneError::BadName {
                name: format!("{format}:{}", path.display()),
                reason: format!("unknown format `{format}` (expected l5kit, waymo or av2)"),
            });
        }
        Ok(SceneSet::from_source(&format!("{format}:{}", path.display())))
    }

    /// Short name for reports: the split name or the file path.
    pub fn name(&self) -> String {
        match self {
            SceneSet::Generated { split, .. } => split.name().to_string(),
            SceneSet::File(p) => p.display().to_string(),
            SceneSet::Lyft { zarr, .. } => format!("l5kit:{}", zarr.display()),
            SceneSet::Waymo(p) => format!("waymo:{}", p.display()),
            SceneSet::Av2(p) => format!("av2:{}", p.display()),
        }
    }

    /// Number of scenes.
    pub fn len(&self) -> Result<usize, SceneError> {
        match self {
            SceneSet::Generated { count, .. } => Ok(*count),
            SceneSet::File(p) => store::count_scenes(p),
            SceneSet::Lyft { zarr, .. } => crate::lyft::count_scenes(zarr),
            SceneSet::Waymo(p) => crate::waymo::count_scenes(p),
            SceneSet::Av2(p) => crate::av2::count_scenes(p),
        }
    }

    /// Whether the set has no scene.
    pub fn is_empty(&self) -> Result<bool, SceneError> {
        Ok(self.len()? == 0)
    }

    /// Calls `f(first_index, scenes)` for consecutive blocks of the set, in order.
    pub fn for_each_block(
        &self,
        mut f: impl FnMut(usize, Vec<Scene>) -> Result<(), SceneError>,
    ) -> Result<(), SceneError> {
        match self {
            SceneSet::Generated { split, count, cache } => {
                let block = if cache.is_some() { CACHE_BLOCK } else { GENERATE_BLOCK };
                let mut start = 0;
                while start < *count {
                    let end = (start + block).min(*count);
                    let scenes = match cache {
                        Some(dir) => cached_block(dir, *split, start, end)?,
                        None => generate_range(*split, start, end)?,
                    };
                    f(start, scenes)?;
                    start = end;
                }
                Ok(())
            }
            SceneSet::File(path) => stream_blocks(|v| store::read_scenes(path, v), f),
            SceneSet::Lyft { zarr, map } => {
                let map = map.as_ref().map(|(pb, meta)| (pb.as_path(), meta.as_path()));
                stream_blocks(|v| crate::lyft::read_scenes_with_map(zarr, map, v), f)
            }
            SceneSet::Waymo(path) => stream_blocks(|v| crate::waymo::read_scenes(path, v), f),
            SceneSet::Av2(path) => stream_blocks(|v| crate::av2::read_scenes(path, v), f),
        }
    }

    /// Scene `index` of the set: generated directly for generated sets, else read from the source.
    pub fn scene(&self, index: usize) -> Result<Scene, SceneError> {
        let count = self.len()?;
        if index >= count {
            return Err(SceneError::NoSuchScene { set: self.name(), index, count });
        }
        match self {
            SceneSet::Generated { split, .. } => generated::generate(*split, index as u64),
            _ => {
                let mut found = None;
                self.for_each_block(|first, block| {
                    if found.is_none() && index < first + block.len() {
                        found = block.into_iter().nth(index - first);
                    }
                    Ok(())
                })?;
                found.ok_or(SceneError::NoSuchScene { set: self.name(), index, count })
            }
        }
    }

    /// Scenes `start..end` of the set, in order (`end` is cut to the set's length). A generated
    /// set makes (or reads from its cache) only the blocks that hold them; other sources are read
    /// through, keeping only the range.
    pub fn load_range(&self, start: usize, end: usize) -> Result<Vec<Scene>, SceneError> {
        match self {
            SceneSet::Generated { split, count, cache } => {
                let end = end.min(*count);
                let Some(dir) = cache else { return generate_range(*split, start.min(end), end) };
                let mut out = Vec::with_capacity(end.saturating_sub(start));
                let mut first = start / CACHE_BLOCK * CACHE_BLOCK;
                while first < end {
                    let last = (first + CACHE_BLOCK).min(*count);
                    let block = cached_block(dir, *split, first, last)?;
                    out.extend(in_range(first, block, start..end));
                    first = last;
                }
                Ok(out)
            }
            _ => {
                let mut out = Vec::new();
                self.for_each_block(|first, block| {
                    out.extend(in_range(first, block, start..end));
                    Ok(())
                })?;
                Ok(out)
            }
        }
    }

    /// Loads the whole set into memory (for small sets such as the held-out one).
    pub fn load_all(&self) -> Result<Vec<Scene>, SceneError> {
        let mut out = Vec::new();
        self.for_each_block(|_, mut b| {
            out.append(&mut b);
            Ok(())
        })?;
        Ok(out)
    }
}

/// The scenes of `block` (whose first scene is number `first`) that fall in `range`.
fn in_range(first: usize, block: Vec<Scene>, range: std::ops::Range<usize>) -> impl Iterator<Item = Scene> {
    block.into_iter().enumerate().filter(move |(i, _)| range.contains(&(first + i))).map(|(_, s)| s)
}

type Visit<'a> = &'a mut dyn FnMut(Scene) -> Result<(), SceneError>;

/// Groups the scenes a reader hands out one by one into blocks for `f`.
fn stream_blocks(
    read: impl FnOnce(Visit<'_>) -> Result<usize, SceneError>,
    mut f: impl FnMut(usize, Vec<Scene>) -> Result<(), SceneError>,
) -> Result<(), SceneError> {
    let mut buf = Vec::new();
    let mut first = 0;
    read(&mut |s| {
        buf.push(s);
        if buf.len() == GENERATE_BLOCK {
            let n = buf.len();
            f(first, std::mem::take(&mut buf))?;
            first += n;
        }
        Ok(())
    })?;
    if !buf.is_empty() {
        f(first, buf)?;
    }
    Ok(())
}

/// Generates scenes `start..end` of `split` in parallel, in index order.
pub fn generate_range(split: Split, start: usize, end: usize) -> Result<Vec<Scene>, SceneError> {
    (start..end).into_par_iter().map(|i| generated::generate(split, i as u64)).collect()
}

/// What the cache files of generated scenes hold, beyond the generator's version: bumped when
/// the scene data gains a field the generator fills (2: the maps' drivable areas), so that a
/// cache written before is made again rather than read without it.
pub const CACHE_FORMAT: u32 = 2;

/// Path of the cache file for scenes `start..end` of `split`.
pub fn cache_file(dir: &Path, split: Split, start: usize, end: usize) -> PathBuf {
    dir.join("scenes").join(format!("gen{GENERATOR_VERSION}-c{CACHE_FORMAT}-{}-{start:06}-{end:06}.mcap", split.name()))
}

/// Why `scenes` are not scenes `start..end` of `split` made by this generator version, if they are
/// not: every scene carries its origin (version, split, index), so a block copied under another
/// name, a held-out block above all, is never taken for training scenes.
fn misplaced(scenes: &[Scene], split: Split, start: usize, end: usize) -> Option<String> {
    if scenes.len() != end - start {
        return Some(format!("holds {} scenes, expected {}", scenes.len(), end - start));
    }
    scenes.iter().zip(start..end).find_map(|(s, i)| {
        let expected =
            SceneOrigin::Generated { version: GENERATOR_VERSION, split: split.name().to_string(), index: i as u64 };
        (s.origin != expected).then(|| format!("scene {} is {:?}, expected {expected:?}", s.id, s.origin))
    })
}

fn cached_block(dir: &Path, split: Split, start: usize, end: usize) -> Result<Vec<Scene>, SceneError> {
    let path = cache_file(dir, split, start, end);
    if path.exists() {
        match store::read_all(&path) {
            Ok(scenes) => match misplaced(&scenes, split, start, end) {
                None => return Ok(scenes),
                Some(why) => tracing::warn!("{}: {why}; regenerating the cached block", path.display()),
            },
            Err(e) => tracing::warn!("{e}; regenerating the cached block"),
        }
    }
    let scenes = generate_range(split, start, end)?;
    store::write_scenes(&path, &scenes)?;
    Ok(scenes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_line_name_is_a_split_or_a_source_with_an_absolute_path() {
        assert_eq!(SceneSet::named("heldout", Some(3), None).unwrap(), SceneSet::generated(Split::Heldout, Some(3)));
        let cached = SceneSet::named("train", None, Some(PathBuf::from("/c"))).unwrap();
        assert_eq!(cached, SceneSet::generated(Split::Train, None).with_cache(PathBuf::from("/c")));
        let here = std::env::current_dir().unwrap();
        assert_eq!(SceneSet::named("waymo:x.tfrecord", None, None).unwrap(), SceneSet::Waymo(here.join("x.tfrecord")));
        assert_eq!(SceneSet::named("s.mcap", None, None).unwrap(), SceneSet::File(here.join("s.mcap")));
        let err = SceneSet::named("s.mcap", Some(2), None).unwrap_err().to_string();
        assert!(err.contains("s.mcap") && err.contains("--count"), "{err}");
        assert!(SceneSet::with_format("nuplan", Path::new("x")).unwrap_err().to_string().contains("nuplan"));
        assert_eq!(SceneSet::with_format("av2", Path::new("/d")).unwrap(), SceneSet::Av2(PathBuf::from("/d")));
    }
}
