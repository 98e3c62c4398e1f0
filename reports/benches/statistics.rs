//! The statistics step of a report on a paper-sized run: 9 planners × 3 seeds × 100 scenes of
//! per-scene results (drawn at random, learned-planner-like), through `summary.json`'s intervals
//! (`harness::summary::planners_summary`), the paired comparisons of `compare.md` and the claims
//! of `claims.md`, each at 10,000 resamples and sign flips, and the performance profiles (57
//! thresholds sharing 2,000 resamples).
//!
//! `cargo bench --workspace --locked --bench statistics`

use criterion::{criterion_group, criterion_main, Criterion};
use harness::experiment::FinishedRun;
use harness::metrics::SceneMetrics;
use harness::results::SceneRow;
use scenarios::rng::Rng;

const PLANNERS: [&str; 9] =
    ["log-replay", "constant-velocity", "idm", "bc-perturb", "bptt", "ppo", "sac", "sac-exkl", "sac-imkl"];

fn run() -> FinishedRun {
    let mut rng = Rng::new(7);
    let mut units = Vec::new();
    for (k, p) in PLANNERS.iter().enumerate() {
        for seed in 0..3u64 {
            let rows = (0..100)
                .map(|i| {
                    let bad = 0.1 + 0.03 * k as f64;
                    let metrics = SceneMetrics {
                        frames: 248,
                        ade_m: 10.0 * rng.unit() + k as f64,
                        d2r_mean_m: 2.0 * rng.unit(),
                        d2r_fail: rng.chance(bad),
                        cf_frames: if rng.chance(bad) { rng.below(30) } else { 0 },
                        cr_frames: if rng.chance(bad) { rng.below(30) } else { 0 },
                        cs_frames: if rng.chance(bad) { rng.below(30) } else { 0 },
                        acc_abs_mean_mps2: 0.5 + 0.5 * rng.unit(),
                        acc_over_2_frames: rng.below(20),
                        acc_frames: 246,
                        passive: rng.chance(bad),
                        ..Default::default()
                    };
                    SceneRow { scene_index: i, scene_id: format!("s{i}"), error: None, metrics }
                })
                .collect();
            units.push((p.to_string(), seed, rows));
        }
    }
    let planners: Vec<String> = PLANNERS.iter().map(|p| p.to_string()).collect();
    FinishedRun {
        manifest: Default::default(),
        planners: planners.clone(),
        seeds: vec![0, 1, 2],
        deterministic: harness::summary::deterministic_planners(&planners, &units),
        units,
    }
}

fn statistics(c: &mut Criterion) {
    let run = run();
    let claims = reports::claims::parse(reports::claims::SOFTCTRL).unwrap();
    let mut g = c.benchmark_group("statistics");
    g.sample_size(10);
    g.bench_function("summary_intervals_9x3x100", |b| {
        b.iter(|| {
            let deterministic = harness::summary::deterministic_planners(&run.planners, &run.units);
            harness::summary::planners_summary(&run.planners, &run.units, &deterministic)
        })
    });
    g.bench_function("compare_and_claims_9x3x100", |b| {
        b.iter(|| {
            let c = reports::compare::compare(&run, "bc-perturb").unwrap();
            (c, reports::claims::check(&run, &claims))
        })
    });
    g.bench_function("profiles_9x3x100", |b| {
        b.iter(|| reports::profiles::profiles(&run, &reports::profiles::metrics()))
    });
    g.finish();
}

criterion_group!(benches, statistics);
criterion_main!(benches);
