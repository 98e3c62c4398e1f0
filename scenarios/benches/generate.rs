//! Generation speed of the embedded world: the 100 held-out scenes on one core, and one scene.
use criterion::{criterion_group, criterion_main, Criterion};
use scenarios::generated::{generate, Split, HELDOUT_SCENES};

fn bench_generate(c: &mut Criterion) {
    let mut g = c.benchmark_group("generate");
    g.sample_size(10);
    g.bench_function("one_heldout_scene", |b| b.iter(|| generate(Split::Heldout, 7).unwrap()));
    g.bench_function("heldout_100_scenes_one_core", |b| {
        b.iter(|| (0..HELDOUT_SCENES as u64).map(|i| generate(Split::Heldout, i).unwrap().frames.len()).sum::<usize>())
    });
    g.finish();
}

criterion_group!(benches, bench_generate);
criterion_main!(benches);
