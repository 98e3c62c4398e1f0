//! A planner against a reference, paired by (seed, scene): both drove the same scene with the
//! same seed, so their difference there removes what makes a scene hard for everyone.
//!
//! `diffs[s][i]` is the planner's per-scene value minus the reference's, at seed `s` and scene
//! `i` (NaN where either is missing). Lower is better for every metric compared, so a negative
//! mean difference is an improvement.

use scenarios::rng::Rng;

use crate::dist::{t_cdf, t_quantile};
use crate::interval::{hierarchical_bootstrap, mean_finite, mean_sd, percentile_interval};
use crate::Interval;

/// What a paired comparison finds.
#[derive(Clone, Debug, PartialEq)]
pub struct Paired {
    /// Mean difference over the (seed, scene) pairs.
    pub mean_diff: f64,
    /// Its hierarchical bootstrap interval (seeds, then scenes within each).
    pub interval: Option<Interval>,
    /// Two-sided p-value of the sign-flip permutation test of "no difference".
    pub p_value: f64,
    /// Probability of improvement: the share of pairs where the planner is lower, ties counted
    /// half.
    pub prob_improvement: f64,
    /// Its hierarchical bootstrap interval.
    pub prob_improvement_interval: Option<Interval>,
    /// Mean difference per seed (over that seed's scenes), for the seeds a test would need.
    pub per_seed: Vec<f64>,
}

fn finite(diffs: &[Vec<f64>]) -> impl Iterator<Item = f64> + '_ {
    diffs.iter().flatten().copied().filter(|d| d.is_finite())
}

fn win(d: f64) -> f64 {
    if d < 0.0 {
        1.0
    } else if d == 0.0 {
        0.5
    } else {
        0.0
    }
}

/// The paired comparison of `diffs` (see the module): bootstrap intervals from `resamples`
/// resamples, the p-value from `permutations` sign flips, all drawn from `rng_seed`.
pub fn compare(diffs: &[Vec<f64>], resamples: usize, permutations: usize, rng_seed: u64, level: f64) -> Paired {
    compare_all(&[diffs], resamples, permutations, rng_seed, level).remove(0)
}

/// [`compare`] of several metrics of one pair of planners at once (`metrics[m]` are metric `m`'s
/// differences, all over the same seeds and scenes): the bootstrap resamples are shared, so
/// each metric's result is the one [`compare`] gives it alone.
pub fn compare_all<D: AsRef<[Vec<f64>]>>(
    metrics: &[D],
    resamples: usize,
    permutations: usize,
    rng_seed: u64,
    level: f64,
) -> Vec<Paired> {
    let metrics: Vec<&[Vec<f64>]> = metrics.iter().map(AsRef::as_ref).collect();
    let Some(first) = metrics.first() else { return vec![] };
    let scenes: Vec<usize> = first.iter().map(Vec::len).collect();
    let k = metrics.len();
    let mut acc = vec![(0.0, 0.0, 0usize); k];
    let mut draws = hierarchical_bootstrap(&scenes, resamples, rng_seed, 2 * k, |r, row| {
        acc.iter_mut().for_each(|a| *a = (0.0, 0.0, 0));
        for (s, pick) in r.draws {
            for &i in pick {
                for (a, m) in acc.iter_mut().zip(&metrics) {
                    let d = m[*s][i];
                    if d.is_finite() {
                        a.0 += d;
                        a.1 += win(d);
                        a.2 += 1;
                    }
                }
            }
        }
        for (j, a) in acc.iter().enumerate() {
            let n = a.2 as f64;
            (row[2 * j], row[2 * j + 1]) = if a.2 == 0 { (f64::NAN, f64::NAN) } else { (a.0 / n, a.1 / n) };
        }
    });
    metrics
        .iter()
        .enumerate()
        .map(|(j, diffs)| {
            let pooled: Vec<f64> = finite(diffs).collect();
            let mean_diff = mean_finite(pooled.iter().copied());
            let prob_improvement = mean_finite(pooled.iter().map(|d| win(*d)));
            let interval = percentile_interval(&mut draws[2 * j], level);
            let prob_improvement_interval = percentile_interval(&mut draws[2 * j + 1], level);
            Paired {
                mean_diff,
                interval,
                p_value: sign_flip_p(&pooled, permutations, rng_seed ^ 0x5157_4e46_4c49_5053),
                prob_improvement,
                prob_improvement_interval,
                per_seed: diffs.iter().map(|s| mean_finite(s.iter().copied())).collect(),
            }
        })
        .collect()
}

/// Two-sided p-value of the sign-flip permutation test that the paired differences `d` are
/// centred on 0: the share of `permutations` random sign patterns whose |Σ ±dᵢ| is at least the
/// observed |Σ dᵢ|, counting the observed pattern itself: (1 + hits) / (1 + permutations). Exact
/// (not asymptotic) for differences symmetric about 0 under the null. 1 when every difference is
/// 0.
pub fn sign_flip_p(d: &[f64], permutations: usize, rng_seed: u64) -> f64 {
    let observed: f64 = d.iter().sum::<f64>().abs();
    let scale: f64 = d.iter().map(|x| x.abs()).sum();
    if scale == 0.0 {
        return 1.0;
    }
    // Sums that differ by rounding only count as equal.
    let tol = 1e-9 * scale;
    let mut rng = Rng::new(rng_seed);
    let mut hits = 0usize;
    let total: f64 = d.iter().sum();
    for _ in 0..permutations {
        // Σ ±dᵢ = 2 Σ_{+} dᵢ − Σ dᵢ: sum the elements whose sign bit is set, without branches.
        let mut plus = 0.0;
        for chunk in d.chunks(64) {
            let bits = rng.next_u64();
            for (j, x) in chunk.iter().enumerate() {
                plus += x * ((bits >> j) & 1) as f64;
            }
        }
        let t = 2.0 * plus - total;
        if t.abs() >= observed - tol {
            hits += 1;
        }
    }
    (1 + hits) as f64 / (1 + permutations) as f64
}

/// Holm's step-down adjustment of `p` (family-wise error over all of them): with the p-values
/// sorted ascending, the i-th (from 0) is multiplied by (m − i), made non-decreasing, and capped
/// at 1; returned in the input order. NaN p-values stay NaN and do not count in m.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..p.len()).filter(|i| p[*i].is_finite()).collect();
    order.sort_by(|a, b| p[*a].total_cmp(&p[*b]).then(a.cmp(b)));
    let m = order.len();
    let mut out = vec![f64::NAN; p.len()];
    let mut running = 0.0f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * p[i]).min(1.0));
        out[i] = running;
    }
    out
}

/// How many seeds a comparison would need.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedsNeeded {
    /// This many seeds give the power asked for.
    Seeds(usize),
    /// More than the largest number tried.
    MoreThan(usize),
    /// No estimate: fewer than two seeds, no spread between them, or no effect.
    Unknown,
}

/// The smallest number of seeds n (2 ≤ n ≤ `max`) at which a two-sided paired t test at level
/// `alpha` over per-seed mean differences would detect the observed effect with probability
/// `power`, taking the observed mean δ and standard deviation σ (ddof 1) of `per_seed` as the
/// truth: power(n) ≈ 1 − T_{n−1}(t_{1−α/2, n−1} − |δ| √n / σ) (the shifted central t
/// approximation of the noncentral t).
pub fn seeds_needed(per_seed: &[f64], alpha: f64, power: f64, max: usize) -> SeedsNeeded {
    let (_, mean, sd) = mean_sd(per_seed);
    let Some(sd) = sd else { return SeedsNeeded::Unknown };
    if sd.is_nan() || sd <= 0.0 || mean == 0.0 {
        return SeedsNeeded::Unknown;
    }
    for k in 2..=max {
        let df = (k - 1) as f64;
        let shift = mean.abs() * (k as f64).sqrt() / sd;
        if 1.0 - t_cdf(t_quantile(1.0 - 0.5 * alpha, df) - shift, df) >= power {
            return SeedsNeeded::Seeds(k);
        }
    }
    SeedsNeeded::MoreThan(max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holm_by_hand() {
        // Sorted 0.01, 0.02, 0.03, 0.04 × 4, 3, 2, 1 = 0.04, 0.06, 0.06, 0.04 → running max
        // 0.04, 0.06, 0.06, 0.06.
        let adj = holm(&[0.03, 0.01, 0.04, 0.02]);
        let want = [0.06, 0.04, 0.06, 0.06];
        for (a, w) in adj.iter().zip(want) {
            assert!((a - w).abs() < 1e-12, "{adj:?}");
        }
        assert_eq!(holm(&[0.5, 0.9]), vec![1.0, 1.0]);
        let with_nan = holm(&[f64::NAN, 0.01]);
        assert!(with_nan[0].is_nan() && with_nan[1] == 0.01);
    }

    #[test]
    fn sign_flips_of_nothing_find_nothing() {
        assert_eq!(sign_flip_p(&[0.0; 10], 100, 1), 1.0);
        // Ten differences of +1: only the all-plus and all-minus patterns reach 10 (2 in 1024).
        let p = sign_flip_p(&[1.0; 10], 20_000, 1);
        assert!((p - 2.0 / 1024.0).abs() < 0.001, "{p}");
    }

    #[test]
    fn seeds_needed_grows_with_the_spread() {
        let few = seeds_needed(&[-10.0, -12.0, -8.0], 0.05, 0.8, 1000);
        let many = seeds_needed(&[-10.0, 10.0, -30.0], 0.05, 0.8, 1000);
        match (few, many) {
            (SeedsNeeded::Seeds(a), SeedsNeeded::Seeds(b)) => assert!(a < b && a <= 4, "{a} {b}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(seeds_needed(&[1.0, 1.0, 1.0], 0.05, 0.8, 100), SeedsNeeded::Unknown);
        assert_eq!(seeds_needed(&[1.0], 0.05, 0.8, 100), SeedsNeeded::Unknown);
    }
}
