//! Cost of the exec protocol per lockstep frame at batch 100: one `step` with 100 views out, 100
//! plans back, against the Python example answering constant actions (`--constant`), so the
//! time is the protocol's (encoding, pipes, decoding on both sides), not planning.
//! `cargo bench -p planners --bench exec_protocol`.

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use harness::kinematics::EgoPose;
use harness::{EgoView, Planner, SceneInfo};
use planners::exec::ExecPlanner;
use scenarios::generated::Split;

fn bench(c: &mut Criterion) {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/exec_planner.py");
    let scenes = scenarios::set::generate_range(Split::Heldout, 0, 100).unwrap();
    let frame = 10;
    let histories: Vec<Vec<EgoPose>> = scenes
        .iter()
        .map(|s| {
            s.frames[..=frame]
                .iter()
                .map(|f| EgoPose { position: f.ego.position, yaw_rad: f.ego.yaw_rad, speed_mps: f.ego.speed_mps })
                .collect()
        })
        .collect();
    let infos: Vec<SceneInfo> = scenes.iter().map(SceneInfo::of).collect();
    let mut group = c.benchmark_group("exec_protocol_batch100");
    group.measurement_time(Duration::from_secs(8));
    for framing in ["jsonl", "msgpack"] {
        let mut p = ExecPlanner::new(
            "exec:bench",
            &format!("python3 {script} --constant --framing {framing}"),
            Duration::from_secs(30),
        );
        p.reset(&infos, 0).unwrap();
        let views: Vec<EgoView<'_>> =
            scenes.iter().zip(&histories).enumerate().map(|(k, (s, h))| EgoView::new(s, k, frame, h)).collect();
        group.bench_function(framing, |b| b.iter(|| p.plan(&views).unwrap()));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
