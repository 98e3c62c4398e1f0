//! Training loops of BC-perturb and BPTT, and the loss each one minimises.

use std::time::Instant;

use scenarios::rng::{mix_seed, Rng};
use scenarios::Scene;
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

use crate::data::TrainScenes;
use crate::decode::UNROLL_MAX_YAW_RAD;
use crate::model::{observation_tensors, xy_scale, xy_scales, Backbone};
use crate::observation::{AGENTS, AGENT_FRAMES, ELEMENTS, FEATURES, POINTS};
use crate::profile::lr_at;
use crate::profile::{Method, Profile};
use crate::samples::{
    curated_refs, open_loop_batch, sample_refs, unroll_batch, Offset, SampleRef, UnrollBatch, FIRST_STATIC,
    STATIC_ELEMENTS,
};
use crate::validation::{
    better_closed_loop, closed_loop_point, ClosedLoopPoint, CurvePoint, TrainEvent, TrainingPlanner,
};
use crate::TrainError;

/// A trained network with its curve.
pub struct Trained {
    /// The parameters.
    pub vs: nn::VarStore,
    /// The network.
    pub net: Backbone,
    /// Loss curve.
    pub curve: Vec<CurvePoint>,
    /// Training samples per second over the whole run.
    pub samples_per_s: f64,
    /// Wall time, s.
    pub seconds: f64,
    /// The step whose weights these are, where closed-loop validation chose them (the point with
    /// the fewest failures); `None`: the last step's.
    pub kept_step: Option<usize>,
}

/// The steps between closed-loop validation points of a run of `steps` (see
/// [`Profile::closed_loop_points`]); `None` when the profile asks for none.
pub fn closed_loop_interval(profile: &Profile, steps: usize) -> Option<usize> {
    (profile.closed_loop_points > 0).then(|| {
        let every = profile.eval_every.max(1);
        ((steps / profile.closed_loop_points) / every * every).max(every)
    })
}

/// The open-loop L1 loss of Urban Driver: mean over B·T·3 of |out − target|, with target positions
/// divided by the per-step scales. `out` `[B, T, 3]`, `targets` `[B, T, 3]` in metres and radians.
pub fn open_loop_loss(out: &Tensor, targets: &Tensor) -> Tensor {
    let t = out.size()[1] as usize;
    let scales = xy_scales(t, out.device());
    let xy = targets.narrow(2, 0, 2) / scales.unsqueeze(0);
    let target = Tensor::cat(&[xy, targets.narrow(2, 2, 1)], 2);
    (out - target).abs().mean(Kind::Float)
}

fn tensor(v: &[f32], shape: &[i64], device: Device) -> Tensor {
    Tensor::from_slice(v).view(shape).to_device(device)
}

/// Moves points `[.., 2+]` (x, y first) from the t0 frame into the frame of the ego at
/// (px, py, yaw) in t0, all `[B]`; `rotate_yaw` subtracts the ego yaw from feature 2.
fn to_ego_frame(points: &Tensor, px: &Tensor, py: &Tensor, yaw: &Tensor, rotate_yaw: bool) -> Tensor {
    let extra = points.dim() - 1;
    let shape: Vec<i64> = std::iter::once(-1).chain(std::iter::repeat_n(1, extra - 1)).collect();
    let (px, py, yaw) = (px.view(&shape[..]), py.view(&shape[..]), yaw.view(&shape[..]));
    let (c, s) = (yaw.cos(), yaw.sin());
    let x = points.select(-1, 0) - &px;
    let y = points.select(-1, 1) - &py;
    let nx = &c * &x + &s * &y;
    let ny = -&s * &x + &c * &y;
    let f = if rotate_yaw { points.select(-1, 2) - &yaw } else { points.select(-1, 2) };
    Tensor::stack(&[nx, ny, f], -1)
}

fn wrap(a: &Tensor) -> Tensor {
    a.sin().atan2(&a.cos())
}

/// The BPTT loss of a batch: the network unrolled `future` steps from t0, each step seeing the
/// scene from where its own previous steps put the ego (agents at their logged poses of that
/// frame, the map as at t0), with the loss of step s (L1 against the log in that step's frame,
/// positions normalised) weighted by `discount^s`. Gradients flow through the whole unroll.
pub fn unroll_loss(net: &Backbone, batch: &UnrollBatch, discount: f64, device: Device) -> Tensor {
    let n = batch.obs.len as i64;
    let future = batch.future;
    let (points, avail, types) = observation_tensors(&batch.obs, device);
    let statics = points.narrow(1, FIRST_STATIC as i64, STATIC_ELEMENTS as i64);
    let statics_avail = avail.narrow(1, FIRST_STATIC as i64, STATIC_ELEMENTS as i64);
    let frames = (AGENT_FRAMES - 1 + future) as i64;
    let agents = tensor(&batch.agents, &[n, AGENTS as i64, frames, 3], device);
    let agents_avail = tensor(&batch.agents_avail, &[n, AGENTS as i64, frames], device);
    let prev = tensor(&batch.ego_prev, &[n, 3], device);
    let prev_avail = tensor(&batch.ego_prev_avail, &[n, 1], device);
    let targets = tensor(&batch.targets, &[n, future as i64, 3], device);
    let (sx, sy) = xy_scale(0);
    let pad_agents = Tensor::zeros([n, AGENTS as i64, (POINTS - AGENT_FRAMES) as i64, 3], (Kind::Float, device));
    let pad_agents_avail = Tensor::zeros([n, AGENTS as i64, (POINTS - AGENT_FRAMES) as i64], (Kind::Float, device));
    let pad_ego = Tensor::zeros([n, 1, (POINTS - 2) as i64, 3], (Kind::Float, device));
    let pad_ego_avail = Tensor::zeros([n, 1, (POINTS - 2) as i64], (Kind::Float, device));
    let ones = Tensor::ones([n, 1], (Kind::Float, device));

    // The ego pose in the t0 frame, and the pose one step before it.
    let zeros = Tensor::zeros([n], (Kind::Float, device));
    let (mut px, mut py, mut pyaw) = (zeros.shallow_clone(), zeros.shallow_clone(), zeros.shallow_clone());
    let mut prev_pose = prev;
    let mut prev_ok = prev_avail;
    let mut total = Tensor::zeros([], (Kind::Float, device));
    for s in 0..future as i64 {
        let idx = Tensor::from_slice(&[3 + s, 2 + s, 1 + s, s]).to_device(device);
        let window = agents.index_select(2, &idx);
        let window_avail = agents_avail.index_select(2, &idx);
        let window = to_ego_frame(&window, &px, &py, &pyaw, true) * window_avail.unsqueeze(-1);
        let prev_local = to_ego_frame(&prev_pose, &px, &py, &pyaw, true) * &prev_ok;
        let ego = Tensor::cat(&[Tensor::zeros([n, 1, 3], (Kind::Float, device)), prev_local.view([n, 1, 3])], 1)
            .view([n, 1, 2, 3]);
        let ego = Tensor::cat(&[ego, pad_ego.shallow_clone()], 2);
        let ego_avail = Tensor::cat(&[ones.view([n, 1, 1]), prev_ok.view([n, 1, 1]), pad_ego_avail.shallow_clone()], 2);
        let stat = to_ego_frame(&statics, &px, &py, &pyaw, false) * statics_avail.unsqueeze(-1);
        let step_points = Tensor::cat(&[ego, Tensor::cat(&[window, pad_agents.shallow_clone()], 2), stat], 1);
        let step_avail = Tensor::cat(
            &[
                ego_avail,
                Tensor::cat(&[window_avail, pad_agents_avail.shallow_clone()], 2),
                statics_avail.shallow_clone(),
            ],
            1,
        );
        debug_assert_eq!(step_points.size(), [n, ELEMENTS as i64, POINTS as i64, FEATURES as i64]);
        let out = net.forward(&step_points, &step_avail, &types); // [n, 1, 3]
        let xn = out.select(2, 0).squeeze_dim(1);
        let yn = out.select(2, 1).squeeze_dim(1);
        let dyaw = (out.select(2, 2).squeeze_dim(1)).tanh() * UNROLL_MAX_YAW_RAD;
        // The logged pose of this step, seen from the current ego.
        let gt = to_ego_frame(&targets.select(1, s), &px, &py, &pyaw, true);
        let err = (&xn - gt.select(1, 0) / sx).abs()
            + (&yn - gt.select(1, 1) / sy).abs()
            + (&dyaw - wrap(&gt.select(1, 2))).abs();
        total += err.mean(Kind::Float) * (discount.powi(s as i32) / 3.0);
        // Step the ego by the prediction.
        let (dx, dy) = (&xn * sx, &yn * sy);
        let (c, si) = (pyaw.cos(), pyaw.sin());
        prev_pose = Tensor::stack(&[px.shallow_clone(), py.shallow_clone(), pyaw.shallow_clone()], 1);
        prev_ok = ones.shallow_clone();
        px = &px + &c * &dx - &si * &dy;
        py = &py + &si * &dx + &c * &dy;
        pyaw = &pyaw + dyaw;
    }
    total / future as f64
}

fn draw_refs(rng: &mut Rng, refs: &[SampleRef], n: usize) -> Vec<SampleRef> {
    (0..n).map(|_| refs[rng.below(refs.len())]).collect()
}

/// The loss of `method` on `refs` (offsets for BC-perturb drawn from `rng`).
fn batch_loss(
    method: Method,
    profile: &Profile,
    net: &Backbone,
    scenes: &[Scene],
    refs: &[SampleRef],
    perturb: Option<&mut Rng>,
    device: Device,
) -> Tensor {
    match method {
        Method::BcPerturb => {
            let (offsets, dropped): (Vec<Offset>, Vec<bool>) = match perturb {
                Some(rng) => refs
                    .iter()
                    .map(|_| {
                        let offset = profile.perturbation.draw(rng);
                        let drop = profile.history_dropout > 0.0 && rng.chance(profile.history_dropout);
                        (offset, drop)
                    })
                    .unzip(),
                None => (vec![Offset::NONE; refs.len()], vec![false; refs.len()]),
            };
            let mut b = open_loop_batch(scenes, refs, profile.horizon, &offsets, profile.route);
            for (i, _) in dropped.iter().enumerate().filter(|(_, d)| **d) {
                b.obs.drop_ego_history(i);
            }
            let (p, a, t) = observation_tensors(&b.obs, device);
            let targets = tensor(&b.targets, &[b.obs.len as i64, profile.horizon as i64, 3], device);
            open_loop_loss(&net.forward(&p, &a, &t), &targets)
        }
        Method::Bptt => {
            let b = unroll_batch(scenes, refs, profile.horizon, profile.route);
            unroll_loss(net, &b, profile.discount, device)
        }
        rl => unreachable!("{} trains in the RL trainer", rl.name()),
    }
}

/// Copies the parameters of a BC-perturb network into a BPTT one: every parameter of the same
/// shape, and of the head's last layer the rows of the first future step (x, y, yaw), the yaw row
/// divided by the unroll's yaw bound so that 0.3·tanh(raw) starts out ≈ BC's yaw.
pub fn init_from_bc(bptt: &mut nn::VarStore, bc: &nn::VarStore) -> Result<(), TrainError> {
    let from = bc.variables();
    tch::no_grad(|| {
        for (name, mut var) in bptt.variables() {
            let src = from.get(&name).ok_or_else(|| TrainError::Torch(format!("BC checkpoint lacks `{name}`")))?;
            if src.size() == var.size() {
                var.copy_(src);
            } else if name.starts_with("head.2.") && src.size()[0] >= 3 && src.size()[1..] == var.size()[1..] {
                let rows = src.narrow(0, 0, 3).copy();
                let _ = rows.narrow(0, 2, 1).g_mul_scalar_(1.0 / UNROLL_MAX_YAW_RAD);
                var.copy_(&rows);
            } else {
                return Err(TrainError::Torch(format!("`{name}`: BC shape {:?}, BPTT {:?}", src.size(), var.size())));
            }
        }
        Ok(())
    })
}

/// Trains `method` under `profile` with `seed` on `train` scenes (window by window when they
/// are streamed), validating on `val` scenes; `init` gives starting parameters (BPTT from
/// BC-perturb, [`init_from_bc`]).
#[allow(clippy::too_many_arguments)]
pub fn train(
    method: Method,
    profile: &Profile,
    seed: u64,
    train: &TrainScenes,
    val: &[Scene],
    device: Device,
    init: Option<&nn::VarStore>,
    mut on_event: impl FnMut(TrainEvent<'_>),
) -> Result<Trained, TrainError> {
    let settings = profile.settings(method).clone();
    tch::manual_seed(mix_seed(&[seed, 0x0074_7261_696e]) as i64);
    let mut vs = nn::VarStore::new(device);
    let net = Backbone::new(&vs.root(), profile.backbone_for(method));
    if let Some(bc) = init {
        init_from_bc(&mut vs, bc)?;
    }
    let mut opt = nn::Adam::default().build(&vs, settings.lr).map_err(|e| TrainError::Torch(e.to_string()))?;
    // The moving average of the weights (Polyak averaging), where the profile asks for one.
    let ema = (profile.weight_ema > 0.0)
        .then(|| crate::model::copy_weights(net.config, &vs).map(|(copy, _)| copy))
        .transpose()
        .map_err(|e| TrainError::Torch(format!("starting the weight average: {e}")))?;
    let mut window = (0, train.window(0)?);
    let training_refs = |scenes: &[Scene]| {
        let all = sample_refs(scenes, profile.horizon);
        if !profile.curate_waits {
            return all;
        }
        let frames = all.len();
        let kept = curated_refs(scenes, all, profile.horizon);
        tracing::info!(
            "{} of {frames} training frames are waits at rest with nothing in view to wait for and left out",
            frames - kept.len()
        );
        kept
    };
    let mut refs = training_refs(&window.1);
    let val_refs_all = sample_refs(val, profile.horizon);
    if refs.is_empty() || val_refs_all.is_empty() {
        return Err(TrainError::Data("no training or validation frames with a full horizon".into()));
    }
    let mut rng = Rng::new(mix_seed(&[seed, method as u64]));
    let mut val_rng = Rng::new(mix_seed(&[seed, 0x76_616c]));
    let val_refs = draw_refs(&mut val_rng, &val_refs_all, profile.val_samples);
    let validate = |net: &Backbone| -> f64 {
        tch::no_grad(|| {
            let mut sum = 0.0;
            let mut n = 0;
            for chunk in val_refs.chunks(64) {
                sum +=
                    batch_loss(method, profile, net, val, chunk, None, device).double_value(&[]) * chunk.len() as f64;
                n += chunk.len();
            }
            sum / n as f64
        })
    };
    // Closed-loop validation: a copy of the network drives the validation scenes whole; the copy
    // of the best point is kept, and its weights restored at the end.
    let cl_every = closed_loop_interval(profile, settings.steps);
    let config = net.config;
    let mut best: Option<(ClosedLoopPoint, usize, nn::VarStore)> = None;
    let mut consider = |step: usize, vs: &nn::VarStore| -> Result<_, TrainError> {
        let mut planner = TrainingPlanner::copy_of(method, config, vs)?;
        let point = closed_loop_point(&mut planner, val, profile.route);
        if best.as_ref().is_none_or(|(b, _, _)| better_closed_loop(&point, b)) {
            best = Some((point.clone(), step, planner.into_weights()));
        }
        Ok(point)
    };
    let started = Instant::now();
    let first = CurvePoint {
        step: 0,
        train_loss: None,
        val_loss: validate(&net),
        samples_per_s: 0.0,
        closed_loop: cl_every.map(|_| consider(0, &vs)).transpose()?,
    };
    on_event(TrainEvent::Curve(&first));
    let mut curve = vec![first];
    let (mut since_loss, mut since_steps, mut since) = (0.0, 0usize, Instant::now());
    for step in 0..settings.steps {
        let k = train.window_at(step, settings.steps);
        if k != window.0 {
            window = (k, train.window(k)?);
            refs = training_refs(&window.1);
            if refs.is_empty() {
                return Err(TrainError::Data(format!("training window {k} has no frame with a full horizon")));
            }
        }
        opt.set_lr(lr_at(step, settings.steps, settings.lr, settings.lr_end));
        let batch = draw_refs(&mut rng, &refs, settings.batch);
        let loss = batch_loss(method, profile, &net, &window.1, &batch, Some(&mut rng), device);
        opt.backward_step(&loss);
        if let Some(avg) = &ema {
            // Warm-up as usual for Polyak averaging: early weights are forgotten quickly.
            let decay = profile.weight_ema.min((1.0 + step as f64) / (10.0 + step as f64));
            crate::model::polyak(avg, &vs, decay);
        }
        let l = loss.double_value(&[]);
        if !l.is_finite() {
            return Err(TrainError::Diverged { step, loss: l });
        }
        since_loss += l;
        since_steps += 1;
        on_event(TrainEvent::Step { done: step + 1, loss: l });
        let done = step + 1;
        if done % profile.eval_every == 0 || done == settings.steps {
            let samples_per_s = (since_steps * settings.batch) as f64 / since.elapsed().as_secs_f64();
            let closed_loop = cl_every
                .filter(|every| done % every == 0 || done == settings.steps)
                .map(|_| consider(done, ema.as_ref().unwrap_or(&vs)))
                .transpose()?;
            let p = CurvePoint {
                step: done,
                train_loss: Some(since_loss / since_steps as f64),
                val_loss: validate(&net),
                samples_per_s,
                closed_loop,
            };
            on_event(TrainEvent::Curve(&p));
            curve.push(p);
            (since_loss, since_steps, since) = (0.0, 0, Instant::now());
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    if let Some(avg) = &ema {
        // Without closed-loop selection, the average is what is kept.
        vs.copy(avg).map_err(|e| TrainError::Torch(format!("keeping the weight average: {e}")))?;
    }
    let mut kept_step = None;
    if let Some((_, step, weights)) = best {
        vs.copy(&weights).map_err(|e| TrainError::Torch(format!("restoring the kept weights: {e}")))?;
        kept_step = Some(step);
    }
    Ok(Trained {
        vs,
        net,
        curve,
        samples_per_s: (settings.steps * settings.batch) as f64 / seconds.max(1e-9),
        seconds,
        kept_step,
    })
}
