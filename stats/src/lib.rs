//! # stats — how sure a planner benchmark can be
//!
//! A benchmark table gives each planner's mean over a few seeds; this crate says how far that
//! mean can be trusted and whether two planners differ, in the spirit of rliable (Agarwal et al.,
//! NeurIPS 2021) for a handful of runs:
//!
//! - [`interval`]: the Student t interval of a mean over seeds; the hierarchical bootstrap over
//!   seeds and the scenes within each (percentile intervals); the interquartile mean.
//! - [`paired`]: a planner against a reference, paired by (seed, scene): the mean difference
//!   with its bootstrap interval, the sign-flip permutation p-value, Holm's correction over a
//!   table of comparisons, the probability of improvement, and how many seeds the observed
//!   effect would need for a given power.
//! - [`dist`]: Student's t CDF and quantiles.
//!
//! Everything is deterministic: resampling draws from [`scenarios::rng::Rng`] seeded by the
//! caller, and nothing depends on thread count.
pub mod dist;
pub mod interval;
pub mod paired;

/// A two-sided interval `[lo, hi]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Interval {
    /// Whether `x` lies in the interval (ends included).
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }
}

/// Resamples a bootstrap draws by default (the and rliable's 10,000).
pub const RESAMPLES: usize = 10_000;
/// Sign flips a permutation test draws by default.
pub const PERMUTATIONS: usize = 10_000;
