//! Cost of the exec protocol per lockstep frame at batch 100: one `step` with 100 views out, 100
//! plans back, against the Python example answering constant actions (`--constant`; the
//! `bench-planner` package in `.venv`, as `scripts/test.sh` installs it), so the
//! time is the protocol's (encoding, pipes, decoding on both sides), not planning.
//! Also the harness side alone: encoding the `step` and decoding the 100 `plans`.
//! `cargo bench -p planners --bench exec_protocol`.

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use harness::kinematics::EgoPose;
use harness::{EgoView, Planner, SceneInfo};
use planners::exec::{decode_plans, encode_step, ExecPlanner, Framing};
use scenarios::generated::Split;

fn bench(c: &mut Criterion) {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let script = format!("{root}/.venv/bin/python -m bench_planner {root}/examples/python/stopper.py");
    let scenes = scenarios::set::generate_range(Split::Heldout, 0, 100).unwrap();
    let frame = 10;
    let histories: Vec<Vec<EgoPose>> =
        scenes.iter().map(|s| s.frames[..=frame].iter().map(|f| EgoPose::from(&f.ego)).collect()).collect();
    let infos: Vec<SceneInfo> = scenes.iter().map(SceneInfo::of).collect();
    let mut group = c.benchmark_group("exec_protocol_batch100");
    group.measurement_time(Duration::from_secs(8));
    for framing in ["jsonl", "msgpack"] {
        let mut p = ExecPlanner::new(
            "exec:bench",
            &format!("{script} --constant --framing {framing}"),
            Duration::from_secs(30),
        );
        p.reset(&infos, 0).unwrap();
        let views: Vec<EgoView<'_>> =
            scenes.iter().zip(&histories).enumerate().map(|(k, (s, h))| EgoView::new(s, k, frame, h)).collect();
        group.bench_function(framing, |b| b.iter(|| p.plan(&views).unwrap()));
    }
    group.finish();

    let views: Vec<EgoView<'_>> =
        scenes.iter().zip(&histories).enumerate().map(|(k, (s, h))| EgoView::new(s, k, frame, h)).collect();
    let plans = serde_json::json!({
        "type": "plans",
        "plans": (0..100).map(|_| serde_json::json!({"kind": "action", "accel_mps2": 0.5, "yaw_rate_radps": -0.01})).collect::<Vec<_>>(),
    });
    let mut group = c.benchmark_group("exec_harness_side_batch100");
    for (name, framing, reply) in [
        ("jsonl", Framing::Jsonl, serde_json::to_vec(&plans).unwrap()),
        ("msgpack", Framing::Msgpack, rmp_serde::to_vec_named(&plans).unwrap()),
    ] {
        let bytes = encode_step(&views, framing).len();
        group.bench_function(format!("{name}_encode_step_{}kB", bytes / 1000), |b| {
            b.iter(|| encode_step(&views, framing))
        });
        group.bench_function(format!("{name}_decode_plans"), |b| b.iter(|| decode_plans(&reply, framing).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
