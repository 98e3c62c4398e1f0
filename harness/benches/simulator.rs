//! The simulator's own cost, without a planner: one step (the unicycle, the collision test of the
//! ego against the frame's agents), the scoring of a whole scene (every metric of every frame), and
//! the reactive agents of a whole scene with the scoring against them.
//! `cargo bench -p harness --bench simulator`.

use criterion::{criterion_group, criterion_main, Criterion};
use harness::agents::{ReactiveIdm, SimulatedAgents};
use harness::collision::first_collision;
use harness::kinematics::{unicycle_step, Action, KinematicLimits};
use harness::metrics::{logged_poses, score, score_with};
use scenarios::generated::Split;

fn bench(c: &mut Criterion) {
    let scenes = scenarios::set::generate_range(Split::Heldout, 0, 4).unwrap();
    let poses: Vec<_> = scenes.iter().map(logged_poses).collect();
    let mut g = c.benchmark_group("simulator");
    g.bench_function("step (unicycle + collision test), per scene-step", |b| {
        let limits = KinematicLimits::DEFAULT;
        let mut k = 0usize;
        b.iter(|| {
            k = (k + 1) % 200;
            let (s, p) = (&scenes[k % 4], &poses[k % 4]);
            let next = unicycle_step(p[k], Action { yaw_rate_radps: 0.1, accel_mps2: 0.5 }, &limits, s.dt_s);
            let ego = s.ego_extent.at(next.position, next.yaw_rad);
            std::hint::black_box(first_collision(&ego, &s.frames[k + 1].agents))
        })
    });
    g.bench_function("score a whole scene (all metrics)", |b| {
        let mut k = 0usize;
        b.iter(|| {
            k = (k + 1) % 4;
            std::hint::black_box(score(&scenes[k], &poses[k]))
        })
    });
    g.bench_function("reactive agents of a whole scene (the IDM of every moving vehicle)", |b| {
        let mut k = 0usize;
        b.iter(|| {
            k = (k + 1) % 4;
            std::hint::black_box(SimulatedAgents::replay(&scenes[k], &poses[k], ReactiveIdm::DEFAULT).now())
        })
    });
    g.bench_function("score a whole scene against reactive agents", |b| {
        let agents: Vec<_> =
            scenes.iter().zip(&poses).map(|(s, p)| SimulatedAgents::replay(s, p, ReactiveIdm::DEFAULT)).collect();
        let mut k = 0usize;
        b.iter(|| {
            k = (k + 1) % 4;
            std::hint::black_box(score_with(&scenes[k], Some(&agents[k]), &poses[k]))
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
