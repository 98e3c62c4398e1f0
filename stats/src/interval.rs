//! Intervals of a planner's metric: over seeds (Student t) and over seeds and scenes (the
//! hierarchical bootstrap), and the interquartile mean.
//!
//! A metric of one seed is computed from that seed's scenes as [`Estimator::Sum`] (a count over
//! scenes: failures, collisions) or [`Estimator::Ratio`] (a mean: a sum of numerators over a sum
//! of denominators, so that means over scored scenes and per-frame shares come out exactly as
//! the tables define them). The planner's value is the mean of its seeds' values.

use scenarios::rng::Rng;

use crate::dist::t_quantile;
use crate::Interval;

/// How one seed's scenes make its value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Estimator {
    /// Σ numerators (a count over the scenes).
    Sum,
    /// Σ numerators / Σ denominators (NaN where the denominators sum to 0: no scored scene).
    Ratio,
}

impl Estimator {
    /// The value from the sums of the numerators and denominators of the scenes taken.
    pub fn of(self, num: f64, den: f64) -> f64 {
        match self {
            Estimator::Sum => num,
            Estimator::Ratio if den > 0.0 => num / den,
            Estimator::Ratio => f64::NAN,
        }
    }
}

/// One metric of one seed, scene by scene: `num[i]` and `den[i]` of scene `i`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SeedCells {
    /// Numerator per scene.
    pub num: Vec<f64>,
    /// Denominator per scene (1 for a scored scene, 0 for one left out; frames for per-frame
    /// shares); unused by [`Estimator::Sum`].
    pub den: Vec<f64>,
}

impl SeedCells {
    /// The seed's value over the scenes `pick` (indices into its scenes, repeats allowed).
    pub fn value(&self, est: Estimator, pick: impl Iterator<Item = usize>) -> f64 {
        let (mut n, mut d) = (0.0, 0.0);
        for i in pick {
            n += self.num[i];
            d += self.den[i];
        }
        est.of(n, d)
    }

    /// The seed's value over all its scenes.
    pub fn total(&self, est: Estimator) -> f64 {
        self.value(est, 0..self.num.len())
    }
}

/// Mean of the finite values (NaN where there is none), as the tables skip a seed whose metric
/// is missing.
pub fn mean_finite(xs: impl IntoIterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in xs.into_iter().filter(|x| x.is_finite()) {
        s += x;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// The `level` (e.g. 0.95) Student t interval of the mean of `xs` (the finite ones):
/// x̄ ± t_{(1+level)/2, n−1} · s / √n. `None` with fewer than two values.
pub fn t_interval(xs: &[f64], level: f64) -> Option<Interval> {
    let (n, mean, sd) = mean_sd(xs);
    let (n, sd) = (n as f64, sd?);
    let half = t_quantile(0.5 + 0.5 * level, n - 1.0) * sd / n.sqrt();
    Some(Interval { lo: mean - half, hi: mean + half })
}

/// The finite values of `xs`: how many, their mean (NaN where there is none) and their sample
/// standard deviation (ddof 1; `None` with fewer than two).
pub fn mean_sd(xs: &[f64]) -> (usize, f64, Option<f64>) {
    let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len() as f64;
    let mean = if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / n };
    let sd = (v.len() > 1).then(|| (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    (v.len(), mean, sd)
}

/// The interquartile mean: the mean of the middle half of the finite values (a quarter,
/// rounded down, cut from each end, as scipy's `trim_mean(x, 0.25)`); NaN where there is none.
/// Reorders `xs`.
pub fn iqm(xs: &mut Vec<f64>) -> f64 {
    xs.retain(|x| x.is_finite());
    let n = xs.len();
    if n == 0 {
        return f64::NAN;
    }
    let lo = n / 4;
    let hi = n - lo;
    xs.select_nth_unstable_by(lo, f64::total_cmp);
    let upper = &mut xs[lo..];
    upper.select_nth_unstable_by(hi - lo - 1, f64::total_cmp);
    upper[..hi - lo].iter().sum::<f64>() / (hi - lo) as f64
}

/// The `q` quantile of sorted `xs` (linear between order statistics, numpy's default).
fn quantile_sorted(xs: &[f64], q: f64) -> f64 {
    let pos = q * (xs.len() - 1) as f64;
    let i = pos.floor() as usize;
    let frac = pos - i as f64;
    if i + 1 < xs.len() {
        xs[i] + frac * (xs[i + 1] - xs[i])
    } else {
        xs[i]
    }
}

/// The percentile interval of bootstrap draws: their (1−level)/2 and (1+level)/2 quantiles,
/// over the finite draws. `None` where fewer than half the draws are finite (a metric missing
/// in most resamples has no interval). Reorders `draws`.
pub fn percentile_interval(draws: &mut Vec<f64>, level: f64) -> Option<Interval> {
    let total = draws.len();
    draws.retain(|x| x.is_finite());
    if draws.is_empty() || 2 * draws.len() < total {
        return None;
    }
    draws.sort_unstable_by(f64::total_cmp);
    Some(Interval { lo: quantile_sorted(draws, 0.5 - 0.5 * level), hi: quantile_sorted(draws, 0.5 + 0.5 * level) })
}

/// One bootstrap resample of a (seeds × scenes) design: the seeds drawn (with replacement), and
/// for each drawn seed the scenes drawn within it (with replacement, as many as it has).
pub struct Resample<'a> {
    /// (seed index, that seed's drawn scene indices), one per drawn seed.
    pub draws: &'a [(usize, Vec<usize>)],
}

/// Runs `resamples` hierarchical bootstrap resamples of a design with `scenes[s]` scenes in
/// seed `s`: each draws as many seeds as there are, with replacement, then within each drawn
/// seed as many scenes as it has, with replacement. `stat` maps a resample to `outputs` values
/// (several metrics share the draws); returns, per output, its `resamples` values in draw
/// order. The draws depend on `rng_seed` only.
pub fn hierarchical_bootstrap(
    scenes: &[usize],
    resamples: usize,
    rng_seed: u64,
    outputs: usize,
    mut stat: impl FnMut(&Resample<'_>, &mut [f64]),
) -> Vec<Vec<f64>> {
    let mut rng = Rng::new(rng_seed);
    let k = scenes.len();
    let mut draws: Vec<(usize, Vec<usize>)> = (0..k).map(|_| (0, Vec::new())).collect();
    let mut out = vec![Vec::with_capacity(resamples); outputs];
    let mut row = vec![0.0; outputs];
    for _ in 0..resamples {
        for d in draws.iter_mut() {
            let s = if k == 1 { 0 } else { rng.below(k) };
            d.0 = s;
            d.1.clear();
            d.1.extend((0..scenes[s]).map(|_| rng.below(scenes[s])));
        }
        stat(&Resample { draws: &draws }, &mut row);
        for (o, v) in out.iter_mut().zip(&row) {
            o.push(*v);
        }
    }
    out
}

/// The bootstrap interval of each of several metrics of one planner, sharing the draws: metric
/// `m` is `(estimator, cells per seed)`, and its value in a resample is the mean over the drawn
/// seeds of the seed's value over its drawn scenes (seeds where it is missing skipped).
pub fn metric_intervals(
    metrics: &[(Estimator, &[SeedCells])],
    resamples: usize,
    rng_seed: u64,
    level: f64,
) -> Vec<Option<Interval>> {
    let Some((_, first)) = metrics.first() else { return vec![] };
    let scenes: Vec<usize> = first.iter().map(|c| c.num.len()).collect();
    let k = metrics.len();
    // Scene-major (numerator, denominator) of every metric, so a resample reads each drawn scene
    // once for all metrics.
    let flat: Vec<Vec<(f64, f64)>> = scenes
        .iter()
        .enumerate()
        .map(|(s, &n)| (0..n).flat_map(|i| metrics.iter().map(move |(_, c)| (c[s].num[i], c[s].den[i]))).collect())
        .collect();
    let mut sums = vec![(0.0, 0.0); k];
    let mut acc = vec![(0.0, 0usize); k];
    let draws = hierarchical_bootstrap(&scenes, resamples, rng_seed, k, |r, row| {
        acc.iter_mut().for_each(|a| *a = (0.0, 0));
        for (s, pick) in r.draws {
            sums.iter_mut().for_each(|x| *x = (0.0, 0.0));
            let cells = &flat[*s];
            for &i in pick {
                for (x, c) in sums.iter_mut().zip(&cells[i * k..(i + 1) * k]) {
                    x.0 += c.0;
                    x.1 += c.1;
                }
            }
            for ((a, x), (est, _)) in acc.iter_mut().zip(&sums).zip(metrics) {
                let v = est.of(x.0, x.1);
                if v.is_finite() {
                    a.0 += v;
                    a.1 += 1;
                }
            }
        }
        for (slot, a) in row.iter_mut().zip(&acc) {
            *slot = if a.1 == 0 { f64::NAN } else { a.0 / a.1 as f64 };
        }
    });
    draws.into_iter().map(|mut d| percentile_interval(&mut d, level)).collect()
}

/// The interquartile mean of per-scene values pooled over seeds (`values[s][i]`, NaN for a
/// scene left out), and its hierarchical bootstrap interval.
pub fn iqm_with_interval(values: &[Vec<f64>], resamples: usize, rng_seed: u64, level: f64) -> (f64, Option<Interval>) {
    iqms_with_intervals(&[values.to_vec()], resamples, rng_seed, level).remove(0)
}

/// [`iqm_with_interval`] of several metrics over the same seeds and scenes at once, sharing the
/// bootstrap draws (each result is the one it gives alone). A resample is a count of draws per
/// (seed, scene); its IQM is read off each metric's values sorted once, by walking them with
/// their counts, instead of sorting every resample.
pub fn iqms_with_intervals(
    metrics: &[Vec<Vec<f64>>],
    resamples: usize,
    rng_seed: u64,
    level: f64,
) -> Vec<(f64, Option<Interval>)> {
    let Some(first) = metrics.first() else { return vec![] };
    let scenes: Vec<usize> = first.iter().map(Vec::len).collect();
    let offsets: Vec<usize> = scenes.iter().scan(0, |acc, n| Some(std::mem::replace(acc, *acc + n))).collect();
    // Per metric: (flat index of the (seed, scene), value) of the finite values, ascending.
    let sorted: Vec<Vec<(usize, f64)>> = metrics
        .iter()
        .map(|values| {
            let mut v: Vec<(usize, f64)> = values
                .iter()
                .enumerate()
                .flat_map(|(s, row)| row.iter().enumerate().map(move |(i, x)| (s, i, *x)))
                .filter(|(_, _, x)| x.is_finite())
                .map(|(s, i, x)| (offsets[s] + i, x))
                .collect();
            v.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            v
        })
        .collect();
    let mut counts = vec![0u32; scenes.iter().sum()];
    let mut draws = hierarchical_bootstrap(&scenes, resamples, rng_seed, metrics.len(), |r, row| {
        counts.iter_mut().for_each(|c| *c = 0);
        for (s, pick) in r.draws {
            for &i in pick {
                counts[offsets[*s] + i] += 1;
            }
        }
        for (slot, order) in row.iter_mut().zip(&sorted) {
            *slot = counted_iqm(order, &counts);
        }
    });
    sorted
        .iter()
        .zip(draws.iter_mut())
        .map(|(order, d)| {
            let ones = vec![1u32; counts.len()];
            (counted_iqm(order, &ones), percentile_interval(d, level))
        })
        .collect()
}

/// Performance profiles (rliable's): the share of runs at or under each of several thresholds,
/// with hierarchical bootstrap intervals. `bins[s]` holds, scene by scene, one bin per profile
/// (`bins[s][i * widths.len() + k]`): the index of the first of profile `k`'s `widths[k]`
/// thresholds that scene `i` of seed `s` is at or under (`widths[k]` where it is above all).
/// The share at threshold `j` is the mean over seeds of the share of a seed's scenes with bin
/// ≤ `j`. Returns, profile after profile, (share, interval) per threshold. A resample bins its
/// drawn scenes into one histogram per seed and sums it once, so every threshold costs a step,
/// not a pass over the scenes.
pub fn profile_shares(
    bins: &[Vec<u32>],
    widths: &[usize],
    resamples: usize,
    rng_seed: u64,
    level: f64,
) -> Vec<(f64, Option<Interval>)> {
    let k = widths.len();
    let outputs: usize = widths.iter().sum();
    // Slot of profile p's bin b in a histogram: each profile has widths[p] + 1 slots.
    let starts: Vec<usize> = widths.iter().scan(0, |acc, w| Some(std::mem::replace(acc, *acc + w + 1))).collect();
    let mut hist = vec![0u32; outputs + k];
    let mut shares = |seed: &[u32], pick: &mut dyn Iterator<Item = usize>, acc: &mut [f64]| {
        hist.iter_mut().for_each(|h| *h = 0);
        let mut n = 0u32;
        for i in pick {
            n += 1;
            for (p, &b) in seed[i * k..(i + 1) * k].iter().enumerate() {
                hist[starts[p] + b as usize] += 1;
            }
        }
        let mut out = 0;
        for (p, &w) in widths.iter().enumerate() {
            let mut under = 0u32;
            for j in 0..w {
                under += hist[starts[p] + j];
                acc[out] += under as f64 / n.max(1) as f64;
                out += 1;
            }
        }
    };
    let seeds = bins.len().max(1) as f64;
    let mut point = vec![0.0; outputs];
    for seed in bins {
        shares(seed, &mut (0..seed.len() / k.max(1)), &mut point);
    }
    point.iter_mut().for_each(|x| *x /= seeds);
    let scenes: Vec<usize> = bins.iter().map(|b| b.len() / k.max(1)).collect();
    let draws = hierarchical_bootstrap(&scenes, resamples, rng_seed, outputs, |r, row| {
        row.iter_mut().for_each(|x| *x = 0.0);
        for (s, pick) in r.draws {
            shares(&bins[*s], &mut pick.iter().copied(), row);
        }
        row.iter_mut().for_each(|x| *x /= r.draws.len() as f64);
    });
    point.into_iter().zip(draws).map(|(x, mut d)| (x, percentile_interval(&mut d, level))).collect()
}

/// The IQM of the multiset holding `counts[j]` copies of each value `(j, x)` of `sorted`
/// (ascending): the mean of ranks ⌊n/4⌋ to n − ⌊n/4⌋ − 1, as [`iqm`] of the expanded values.
fn counted_iqm(sorted: &[(usize, f64)], counts: &[u32]) -> f64 {
    let n: u64 = sorted.iter().map(|(j, _)| counts[*j] as u64).sum();
    if n == 0 {
        return f64::NAN;
    }
    let (lo, hi) = (n / 4, n - n / 4);
    let (mut at, mut sum) = (0u64, 0.0);
    for (j, x) in sorted {
        let c = counts[*j] as u64;
        let (from, to) = (at.max(lo), (at + c).min(hi));
        if to > from {
            sum += x * (to - from) as f64;
        }
        at += c;
        if at >= hi {
            break;
        }
    }
    sum / (hi - lo) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iqm_cuts_a_quarter_from_each_end() {
        // 8 values (sorted −50, 1, 2, 3, 4, 5, 6, 100): 2 cut from each end, the mean of 2, 3, 4, 5.
        let mut v = vec![100.0, 1.0, 6.0, 3.0, 5.0, 4.0, 2.0, -50.0];
        assert_eq!(iqm(&mut v), 3.5);
        // 5 values: one cut from each end.
        let mut v = vec![1.0, 2.0, 3.0, 4.0, 1000.0];
        assert_eq!(iqm(&mut v), 3.0);
        let mut v = vec![f64::NAN, 2.0];
        assert_eq!(iqm(&mut v), 2.0);
        assert!(iqm(&mut vec![]).is_nan());
    }

    #[test]
    fn the_counted_iqm_is_the_iqm_of_the_expanded_values() {
        let values = vec![vec![3.0, 1.0, 9.0, f64::NAN], vec![4.0, 4.0, -2.0, 7.0]];
        let (point, _) = iqm_with_interval(&values, 10, 1, 0.95);
        let mut all: Vec<f64> = values.iter().flatten().copied().collect();
        assert_eq!(point, iqm(&mut all));
        // A multiset with repeats, against expanding it.
        let sorted = vec![(0, -1.0), (2, 0.5), (1, 2.0), (3, 8.0)];
        let counts = [3, 1, 0, 2];
        let mut expanded = vec![-1.0, -1.0, -1.0, 2.0, 8.0, 8.0];
        assert_eq!(counted_iqm(&sorted, &counts), iqm(&mut expanded));
    }

    #[test]
    fn ratio_and_sum_estimators() {
        let c = SeedCells { num: vec![2.0, 4.0, 0.0], den: vec![1.0, 1.0, 0.0] };
        assert_eq!(c.total(Estimator::Ratio), 3.0);
        assert_eq!(c.total(Estimator::Sum), 6.0);
        assert!(c.value(Estimator::Ratio, [2usize].into_iter()).is_nan());
        assert_eq!(c.value(Estimator::Sum, [0usize, 0].into_iter()), 4.0);
    }

    #[test]
    fn t_interval_by_hand() {
        // Mean 2, s = 1, n = 3: 2 ± 4.3027 / √3.
        let i = t_interval(&[1.0, 2.0, 3.0], 0.95).unwrap();
        assert!((i.hi - 2.0 - 4.302_653 / 3f64.sqrt()).abs() < 1e-5, "{i:?}");
        assert!(t_interval(&[1.0], 0.95).is_none());
    }

    #[test]
    fn profile_shares_count_scenes_under_each_threshold() {
        // Two profiles (2 and 3 thresholds), two seeds of four scenes.
        let bins = vec![vec![0, 0, 1, 3, 2, 1, 0, 2], vec![1, 0, 1, 1, 2, 3, 2, 3]];
        let got = profile_shares(&bins, &[2, 3], 500, 3, 0.95);
        let share = |p: usize, j: u32| {
            let per_seed = |b: &Vec<u32>| (0..4).filter(|i| b[i * 2 + p] <= j).count() as f64 / 4.0;
            (per_seed(&bins[0]) + per_seed(&bins[1])) / 2.0
        };
        let want = [share(0, 0), share(0, 1), share(1, 0), share(1, 1), share(1, 2)];
        for ((x, band), w) in got.iter().zip(want) {
            assert!((x - w).abs() < 1e-12, "{x} vs {w}");
            let band = band.unwrap();
            assert!(band.lo <= *x && *x <= band.hi);
        }
        assert_eq!(got, profile_shares(&bins, &[2, 3], 500, 3, 0.95));
    }

    #[test]
    fn the_bootstrap_is_deterministic_and_depends_on_its_seed() {
        let cells = vec![SeedCells { num: (0..50).map(|i| (i % 7) as f64).collect(), den: vec![1.0; 50] }; 3];
        let a = metric_intervals(&[(Estimator::Ratio, &cells)], 500, 1, 0.95);
        let b = metric_intervals(&[(Estimator::Ratio, &cells)], 500, 1, 0.95);
        let c = metric_intervals(&[(Estimator::Ratio, &cells)], 500, 2, 0.95);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a[0].unwrap().contains(cells[0].total(Estimator::Ratio)));
    }
}
