//! The packed backbone pass (subgraph on the points that exist, split linear maps) is the plain
//! pass over every point slot: same weights and inputs give the same features and the same
//! gradients, to rounding, at the cpu and the paper sizes, with and without ego history.

use learned::model::{observation_tensors, Backbone, BackboneConfig};
use learned::observation::{ObsInput, ObservationBatch, ELEMENTS, FEATURES, FIRST_CROSSWALK, FIRST_LANE, POINTS};
use learned::tch::{self, nn, Device, Kind, Tensor};
use learned::Profile;
use scenarios::generated::Split;

/// Observations of held-out scenes at several frames, one of them with holes punched in its
/// lanes' availability (a lane leaving and re-entering the 35 m disc) and one with no lanes and
/// no crosswalks at all.
fn batch() -> ObservationBatch {
    let scenes = scenarios::set::generate_range(Split::Heldout, 0, 2).unwrap();
    let inputs: Vec<ObsInput<'_>> =
        [(0, 1), (0, 90), (1, 5), (1, 200), (0, 240)].iter().map(|&(s, t)| ObsInput::from_log(&scenes[s], t)).collect();
    let mut b = ObservationBatch::build(&inputs);
    for e in FIRST_LANE..FIRST_LANE + 5 {
        for p in (3..POINTS).step_by(3) {
            b.avail[(ELEMENTS + e) * POINTS + p] = 0;
        }
    }
    for e in FIRST_LANE..ELEMENTS {
        for p in 0..POINTS {
            b.avail[(2 * ELEMENTS + e) * POINTS + p] = 0;
        }
    }
    const { assert!(FIRST_CROSSWALK < ELEMENTS) };
    b
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    (a - b).abs().max().double_value(&[])
}

fn max_abs(a: &Tensor) -> f64 {
    a.abs().max().double_value(&[])
}

/// Held by each check from its seed to its last comparison: libtorch's random generator and its
/// thread count are the process's, and the tests of this file run side by side.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn check(config: BackboneConfig) {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    // The same weights and one libtorch thread, so the comparison below is the same every run.
    // With the two checks drawing their weights from the one generator at once, and libtorch
    // splitting its reductions over threads, the gradients' rounding changed from run to run and
    // about one run in six went past the tolerance (1.1e-3 and 1.7e-3 of the scale at the paper
    // size, on an idle 2-core machine); alone on one thread the largest difference is 6.8e-4 of
    // its scale, every run.
    tch::set_num_threads(1);
    tch::manual_seed(7);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Backbone::new(&vs.root(), config);
    let b = batch();
    let (p, a, t) = observation_tensors(&b, Device::Cpu);
    let existing = a.sum(Kind::Float).double_value(&[]);
    assert!(existing < 0.4 * (b.len * ELEMENTS * POINTS) as f64, "most slots are empty ({existing} exist)");

    let packed = net.features(&p, &a, &t);
    let dense = net.features_dense(&p, &a, &t);
    assert_eq!(packed.size(), dense.size());
    let scale = max_abs(&dense).max(1.0);
    let d = max_abs_diff(&packed, &dense);
    assert!(d <= 1e-5 * scale, "{config:?}: features differ by {d} (scale {scale})");
    // The whole head too.
    let (hp, hd) = (net.head_output(&packed), net.head_output(&dense));
    let d = max_abs_diff(&hp, &hd);
    assert!(d <= 1e-5 * max_abs(&hd).max(1.0), "{config:?}: head outputs differ by {d}");

    // Same gradients for every weight (training follows the same path).
    let weights = vs.trainable_variables();
    // The head's weights get no gradient from the features (`None`).
    let grads = |out: Tensor| -> Vec<Option<Tensor>> {
        for w in &weights {
            let mut g = w.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
        (&out * out.ones_like().cumsum(1, Kind::Float)).sum(Kind::Float).backward();
        weights.iter().map(|w| Some(w.grad()).filter(|g| g.defined()).map(|g| g.copy())).collect()
    };
    let gp = grads(net.features(&p, &a, &t));
    let gd = grads(net.features_dense(&p, &a, &t));
    // ... and for the input points (BPTT's unroll differentiates through the ego's own poses).
    let point_grad = |f: &dyn Fn(&Tensor) -> Tensor| {
        let q = p.copy().set_requires_grad(true);
        let out = f(&q);
        (&out * out.ones_like().cumsum(1, Kind::Float)).sum(Kind::Float).backward();
        q.grad()
    };
    let (qp, qd) = (point_grad(&|q| net.features(q, &a, &t)), point_grad(&|q| net.features_dense(q, &a, &t)));
    // Sums over the batch as well, so the same tolerance as the weights' (below).
    let (d, scale) = (max_abs_diff(&qp, &qd), max_abs(&qd).max(1.0));
    assert!(d <= 1e-3 * scale, "{config:?}: gradients of the points differ by {d} (scale {scale})");
    assert!(gd.iter().filter(|g| g.is_some()).count() > 10, "the backbone's weights have gradients");
    let overall = gd.iter().flatten().map(max_abs).fold(0.0, f64::max);
    for (i, (x, y)) in gp.iter().zip(&gd).enumerate() {
        assert_eq!(x.is_some(), y.is_some(), "weight {i}");
        let (Some(x), Some(y)) = (x, y) else { continue };
        let d = max_abs_diff(x, y);
        // A weight whose gradient is zero but for rounding (a key bias under the softmax) is
        // judged against the gradients' overall scale.
        let s = max_abs(y).max(1e-2 * overall);
        // Gradients are sums over the whole batch, which the two passes round in different
        // orders: 1e-3 of their scale. A wrong gradient path is off by the order of the scale
        // itself.
        assert!(d <= 1e-3 * s, "{config:?}: gradient of weight {i} differs by {d} (scale {s})");
    }
}

#[test]
fn the_packed_pass_is_the_dense_pass_at_the_cpu_size() {
    let cpu = Profile::named("cpu").unwrap().backbone;
    check(cpu);
    check(BackboneConfig { ego_history: !cpu.ego_history, ..cpu });
}

#[test]
fn the_packed_pass_is_the_dense_pass_at_the_paper_size() {
    check(BackboneConfig::paper(12));
}

/// The `cpu` network reads its speed from the scene, not from the ego one frame ago (it copied
/// that speed, `docs/learned.md` "Without the ego history"): moving the previous ego point leaves
/// its output as it was, where a network with the history sees the change.
#[test]
fn the_cpu_network_does_not_read_the_ego_history() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let cpu = Profile::named("cpu").unwrap().backbone;
    assert!(!cpu.ego_history);
    let b = batch();
    let mut faster = b.clone();
    for i in 0..faster.len {
        assert!(faster.available(i, 0, 1), "observation {i} has a history point");
        // The ego a step behind at about 20 m/s more than before.
        faster.points[(i * ELEMENTS * POINTS + 1) * FEATURES] -= 2.0;
    }
    for (config, reads) in [(cpu, false), (BackboneConfig { ego_history: true, ..cpu }, true)] {
        tch::manual_seed(11);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Backbone::new(&vs.root(), config);
        let out = |b: &ObservationBatch| {
            let (p, a, t) = observation_tensors(b, Device::Cpu);
            tch::no_grad(|| net.forward(&p, &a, &t))
        };
        let d = max_abs_diff(&out(&b), &out(&faster));
        assert_eq!(d > 1e-4, reads, "{config:?}: the output moved by {d}");
    }
}
