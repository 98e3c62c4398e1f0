//! The intervals and tests do what they claim on simulated data with a known truth: intervals
//! cover the true mean in about 95 % of data sets, p-values under the null are uniform, and a
//! large effect is found. Every simulation is seeded, so the counts below are the same on every
//! run and machine.

use scenarios::rng::Rng;
use stats::interval::{metric_intervals, t_interval, Estimator, SeedCells};
use stats::paired::{compare, sign_flip_p};

const DATA_SETS: usize = 2000;

#[test]
fn the_t_interval_over_three_seeds_covers_the_mean() {
    let mut rng = Rng::new(11);
    let covered = (0..DATA_SETS)
        .filter(|_| {
            // Three seeds' values, normal around 40 with sd 12 (a learned planner's failures).
            let xs: Vec<f64> = (0..3).map(|_| 40.0 + 12.0 * rng.normal()).collect();
            t_interval(&xs, 0.95).unwrap().contains(40.0)
        })
        .count();
    let share = covered as f64 / DATA_SETS as f64;
    eprintln!("coverage {share}");
    assert!((0.93..=0.97).contains(&share), "coverage {share}");
}

/// Scenes of one seed where each fails by a D2R with probability 0.15 and collides with
/// probability 0.25: failures per scene 0, 1 or 2, mean 0.4, so the expected count over 100
/// scenes is 40.
fn failure_counts(rng: &mut Rng, scenes: usize) -> SeedCells {
    let num = (0..scenes).map(|_| rng.chance(0.15) as u8 as f64 + rng.chance(0.25) as u8 as f64).collect();
    SeedCells { num, den: vec![1.0; scenes] }
}

#[test]
fn the_bootstrap_over_scenes_covers_the_expected_count() {
    // One seed (a deterministic planner): the hierarchical bootstrap is the plain bootstrap
    // over scenes.
    let mut rng = Rng::new(12);
    let covered = (0..DATA_SETS)
        .filter(|k| {
            let cells = [failure_counts(&mut rng, 100)];
            let i = metric_intervals(&[(Estimator::Sum, &cells)], 1000, *k as u64, 0.95)[0].unwrap();
            i.contains(40.0)
        })
        .count();
    let share = covered as f64 / DATA_SETS as f64;
    eprintln!("coverage {share}");
    assert!((0.93..=0.97).contains(&share), "coverage {share}");
}

#[test]
fn the_hierarchical_bootstrap_covers_the_mean_of_a_two_level_population() {
    // Ten seeds, each with its own level (sd 0.1 around 0.4 per scene), then 100 scenes within
    // it: the model the resampling assumes (seeds drawn, then scenes within each).
    let mut rng = Rng::new(13);
    let covered = (0..DATA_SETS / 2)
        .filter(|k| {
            let cells: Vec<SeedCells> = (0..10)
                .map(|_| {
                    let level = 0.4 + 0.1 * rng.normal();
                    let num = (0..100).map(|_| level + 0.5 * rng.normal()).collect();
                    SeedCells { num, den: vec![1.0; 100] }
                })
                .collect();
            let i = metric_intervals(&[(Estimator::Ratio, &cells)], 1000, *k as u64, 0.95)[0].unwrap();
            i.contains(0.4)
        })
        .count();
    let share = covered as f64 / (DATA_SETS / 2) as f64;
    eprintln!("coverage {share}");
    assert!((0.93..=0.97).contains(&share), "coverage {share}");
}

/// Kolmogorov–Smirnov distance of `p` from the uniform distribution on [0, 1].
fn ks_uniform(p: &mut [f64]) -> f64 {
    p.sort_by(f64::total_cmp);
    let n = p.len() as f64;
    p.iter().enumerate().map(|(i, x)| (x - i as f64 / n).abs().max(((i + 1) as f64 / n - x).abs())).fold(0.0, f64::max)
}

#[test]
fn sign_flip_p_values_are_uniform_under_the_null_and_reject_an_effect() {
    let mut rng = Rng::new(14);
    // Null: 3 seeds × 20 scenes of differences symmetric about 0 (a skewed magnitude, a random
    // sign).
    let null_p = |magnitude: &dyn Fn(&mut Rng) -> f64, rng: &mut Rng| -> Vec<f64> {
        (0..DATA_SETS)
            .map(|k| {
                let d: Vec<f64> = (0..60)
                    .map(|_| {
                        let m = magnitude(rng);
                        if rng.chance(0.5) {
                            m
                        } else {
                            -m
                        }
                    })
                    .collect();
                sign_flip_p(&d, 999, k as u64)
            })
            .collect()
    };
    let rejected = |p: &[f64]| p.iter().filter(|x| **x < 0.05).count() as f64 / DATA_SETS as f64;
    let mut p = null_p(&|r: &mut Rng| -(1.0 - r.unit()).ln(), &mut rng);
    let ks = ks_uniform(&mut p);
    // The 1 % critical value of the KS statistic for 2,000 draws is 0.036; p-values take steps
    // of 1/1000, so the bound is a little looser.
    assert!(ks < 0.045, "KS distance {ks}");
    assert!((0.035..=0.065).contains(&rejected(&p)), "rejection rate under the null {}", rejected(&p));
    // Paired failure counts are integers with many ties (0, ±1, ±4 here): the test is then
    // conservative, never liberal.
    let p = null_p(&|r: &mut Rng| (r.below(3) as f64).powi(2), &mut rng);
    assert!(rejected(&p) <= 0.06, "rejection rate under the null with ties {}", rejected(&p));

    // An effect of 2 standard deviations of the differences, 3 seeds × 4 scenes.
    let found = (0..DATA_SETS / 4)
        .filter(|k| {
            let diffs: Vec<Vec<f64>> = (0..3).map(|_| (0..4).map(|_| -2.0 + rng.normal()).collect()).collect();
            compare(&diffs, 200, 999, *k as u64, 0.95).p_value < 0.05
        })
        .count() as f64
        / (DATA_SETS / 4) as f64;
    assert!(found >= 0.9, "power {found}");
}
