//! A whole held-out scene in closed loop with each rule baseline (planner, simulator and
//! scoring). `cargo bench -p planners --bench closed_loop`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use harness::runner::{simulate, SimConfig};
use scenarios::generated::Split;

fn bench(c: &mut Criterion) {
    let scenes = scenarios::set::generate_range(Split::Heldout, 0, 1).unwrap();
    let indexed = [(0usize, &scenes[0])];
    let mut g = c.benchmark_group("closed_loop_scene");
    g.sample_size(20);
    for name in planners::BASELINES {
        let mut planner = planners::create(name).unwrap();
        g.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| std::hint::black_box(simulate(planner.as_mut(), &indexed, 0, &SimConfig::default(), |_| {})))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
