//! Work units and static sharding: a run is cut into self-contained units of (planner, seed, block
//! of consecutive scenes); shard I of N runs the units whose stable hash is I modulo N. The units
//! and their results never depend on N or on which machine ran them, so any split of the work
//! merges back into the same run (`bench merge`).
//!
//! The shard index comes from `--shard I/N`, or, with `--shards N`, from the scheduler:
//! `SLURM_ARRAY_TASK_ID` (Slurm job arrays) or `JOB_COMPLETION_INDEX` (Kubernetes Indexed Jobs).

use sha2::{Digest, Sha256};

/// Scenes per block unless the run says otherwise.
pub const DEFAULT_SCENE_BLOCK: usize = 25;

/// Environment variables that carry a shard index, in the order they are read.
pub const INDEX_VARS: [&str; 2] = ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"];

/// Shard `index` of `count`. (Fields in alphabetical order, as manifests list them.)
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// Number of shards.
    pub count: usize,
    /// 0-based index.
    pub index: usize,
}

/// Why a shard could not be told.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    /// `--shard` is not of the form `I/N`.
    #[error("`{spec}`: expected I/N, e.g. 0/4")]
    Format {
        /// What was given.
        spec: String,
    },
    /// The index or the count is not a number.
    #[error("{from}: the shard {part} `{value}` is not a number")]
    NotANumber {
        /// Where it came from: `` `I/N` `` or `VAR=VALUE`.
        from: String,
        /// `index` or `count`.
        part: &'static str,
        /// The text that is not a number.
        value: String,
    },
    /// The index is not below the count.
    #[error("{from}shard index {index} must be below the shard count {count}")]
    OutOfRange {
        /// Where it came from (`` `I/N`: `` or `VAR=VALUE: `), or nothing.
        from: String,
        /// The index.
        index: usize,
        /// The count.
        count: usize,
    },
    /// `--shards N` was given, but no scheduler variable holds the index.
    #[error("--shards {count} needs the shard index in {}", INDEX_VARS.join(" or "))]
    NoIndex {
        /// The shard count asked for.
        count: usize,
    },
}

impl Shard {
    /// Parses `I/N` (0 ≤ I < N).
    pub fn parse(s: &str) -> Result<Shard, ShardError> {
        let (i, n) = s.split_once('/').ok_or_else(|| ShardError::Format { spec: s.into() })?;
        let number = |part, value: &str| {
            value.trim().parse::<usize>().map_err(|_| ShardError::NotANumber {
                from: format!("`{s}`"),
                part,
                value: value.into(),
            })
        };
        let (index, count) = (number("index", i)?, number("count", n)?);
        Shard::checked(index, count, format!("`{s}`: "))
    }

    /// Shard `index` of `count`, checked.
    pub fn new(index: usize, count: usize) -> Result<Shard, ShardError> {
        Shard::checked(index, count, String::new())
    }

    fn checked(index: usize, count: usize, from: String) -> Result<Shard, ShardError> {
        if count == 0 || index >= count {
            return Err(ShardError::OutOfRange { from, index, count });
        }
        Ok(Shard { index, count })
    }

    /// Shard of `count` whose index the scheduler set ([`INDEX_VARS`]), read through `var`.
    pub fn from_env(count: usize, var: impl Fn(&str) -> Option<String>) -> Result<Shard, ShardError> {
        for name in INDEX_VARS {
            if let Some(v) = var(name) {
                let index = v.trim().parse::<usize>().map_err(|_| ShardError::NotANumber {
                    from: format!("{name}={v}"),
                    part: "index",
                    value: v.clone(),
                })?;
                return Shard::checked(index, count, format!("{name}={v}: "));
            }
        }
        Err(ShardError::NoIndex { count })
    }

    /// Whether the unit with this key belongs to the shard.
    pub fn contains(&self, key: &str) -> bool {
        stable_hash(key) % self.count as u64 == self.index as u64
    }
}

/// A hash of `key` that is the same on every machine and version: the first 8 bytes of its
/// SHA-256, little-endian.
pub fn stable_hash(key: &str) -> u64 {
    let d = Sha256::digest(key.as_bytes());
    u64::from_le_bytes(d[..8].try_into().expect("8 bytes"))
}

/// Scenes `first..end` of the set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Block {
    /// First scene index.
    pub first: usize,
    /// One past the last scene index.
    pub end: usize,
}

/// The blocks of a set of `scenes` scenes, `size` scenes each (the last may be shorter).
pub fn blocks(scenes: usize, size: usize) -> Vec<Block> {
    let size = size.max(1);
    (0..scenes).step_by(size).map(|first| Block { first, end: (first + size).min(scenes) }).collect()
}

/// One work unit: a planner (its name; learned planners will add their checkpoint hash), a seed
/// and a block of scenes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WorkUnit<'a> {
    /// Planner name.
    pub planner: &'a str,
    /// Seed.
    pub seed: u64,
    /// Scenes.
    pub block: Block,
}

impl WorkUnit<'_> {
    /// The key sharding hashes.
    pub fn key(&self) -> String {
        format!("planner={};seed={};scenes={}-{}", self.planner, self.seed, self.block.first, self.block.end)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_units() {
        let units: Vec<String> = (0..200)
            .map(|k| {
                WorkUnit { planner: "idm", seed: k % 3, block: Block { first: k as usize, end: k as usize + 1 } }.key()
            })
            .collect();
        let n = 3;
        let mut per_shard = vec![0; n];
        for u in &units {
            let owners: Vec<usize> = (0..n).filter(|i| Shard { index: *i, count: n }.contains(u)).collect();
            assert_eq!(owners.len(), 1, "{u} belongs to exactly one shard");
            per_shard[owners[0]] += 1;
        }
        assert!(per_shard.iter().all(|c| *c > 40), "{per_shard:?}: the hash spreads the units");
        // Stable across machines and versions: the value Python's hashlib gives for the same key.
        assert_eq!(stable_hash("planner=idm;seed=0;scenes=0-25"), 6_925_699_915_488_893_705);
    }

    #[test]
    fn shard_indices_come_from_flags_or_the_scheduler() {
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { index: 2, count: 4 });
        assert!(Shard::parse("4/4").is_err() && Shard::parse("x/4").is_err() && Shard::parse("3").is_err());
        let slurm = |k: &str| (k == "SLURM_ARRAY_TASK_ID").then(|| "1".to_string());
        assert_eq!(Shard::from_env(3, slurm).unwrap(), Shard { index: 1, count: 3 });
        let k8s = |k: &str| (k == "JOB_COMPLETION_INDEX").then(|| "2".to_string());
        assert_eq!(Shard::from_env(3, k8s).unwrap(), Shard { index: 2, count: 3 });
        assert!(Shard::from_env(3, |_| None).unwrap_err().to_string().contains("SLURM_ARRAY_TASK_ID"));
        assert_eq!(
            Shard::parse("4/4").unwrap_err().to_string(),
            "`4/4`: shard index 4 must be below the shard count 4"
        );
        assert!(matches!(Shard::parse("x/4"), Err(ShardError::NotANumber { part: "index", .. })));
        assert!(Shard::from_env(2, k8s).is_err(), "index 2 of 2");
    }

    #[test]
    fn blocks_cover_the_set_in_order() {
        assert_eq!(
            blocks(5, 2),
            vec![Block { first: 0, end: 2 }, Block { first: 2, end: 4 }, Block { first: 4, end: 5 }]
        );
        assert_eq!(blocks(0, 25), vec![]);
    }
}
