//! Backbone forward passes at batch 1, 16 and 100 (the cpu profile's sizes and the paper's), the
//! packed pass against the plain dense one, a training step (forward and backward at batch 64),
//! and observation building, on held-out scenes. `cargo bench --workspace --bench backbone`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use learned::model::{observation_tensors, Backbone, BackboneConfig};
use learned::observation::{ObsInput, ObservationBatch};
use learned::tch::{nn, Device, Kind};
use learned::Profile;
use scenarios::generated::Split;

fn inputs(scenes: &[scenarios::Scene], n: usize) -> Vec<ObsInput<'_>> {
    (0..n).map(|i| ObsInput::from_log(&scenes[i % scenes.len()], 10 + (i * 7) % 200)).collect()
}

fn bench(c: &mut Criterion) {
    learned::set_torch_threads(None);
    let scenes = scenarios::set::generate_range(Split::Heldout, 0, 4).unwrap();
    let mut obs = c.benchmark_group("observation");
    for n in [1usize, 100] {
        let ins = inputs(&scenes, n);
        obs.bench_with_input(BenchmarkId::new("build", n), &ins, |b, ins| b.iter(|| ObservationBatch::build(ins)));
    }
    obs.finish();

    let configs = [("cpu", Profile::named("cpu").unwrap().backbone), ("paper", BackboneConfig::paper(12))];
    let mut g = c.benchmark_group("backbone_forward");
    g.sample_size(10);
    for (name, config) in configs {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Backbone::new(&vs.root(), config);
        for n in [1usize, 16, 100] {
            let batch = ObservationBatch::build(&inputs(&scenes, n));
            let (p, a, t) = observation_tensors(&batch, Device::Cpu);
            g.bench_function(BenchmarkId::new(name, n), |b| {
                b.iter(|| learned::tch::no_grad(|| net.forward(&p, &a, &t)))
            });
            g.bench_function(BenchmarkId::new(format!("{name}-dense"), n), |b| {
                b.iter(|| learned::tch::no_grad(|| net.head_output(&net.features_dense(&p, &a, &t))))
            });
        }
    }
    g.finish();

    // Forward and backward of the cpu backbone at the cpu profile's BC batch (64).
    let mut g = c.benchmark_group("backbone_train_step");
    g.sample_size(10);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Backbone::new(&vs.root(), Profile::named("cpu").unwrap().backbone);
    let batch = ObservationBatch::build(&inputs(&scenes, 64));
    let (p, a, t) = observation_tensors(&batch, Device::Cpu);
    g.bench_function("cpu/64", |b| b.iter(|| net.forward(&p, &a, &t).square().sum(Kind::Float).backward()));
    g.bench_function("cpu-dense/64", |b| {
        b.iter(|| net.head_output(&net.features_dense(&p, &a, &t)).square().sum(Kind::Float).backward())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
