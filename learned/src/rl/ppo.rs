//! PPO on the frozen shared features: rollouts of whole episodes, GAE, the clipped surrogate.

use crate::data::TrainScenes;
use scenarios::rng::{mix_seed, Rng};
use tch::nn::{self, OptimizerConfig};
use tch::{Kind, Tensor};

use crate::profile::lr_at;
use crate::profile::{Method, Profile};
use crate::rl_losses::{gae, gaussian_log_prob, ppo_clip_loss};
use crate::validation::{ClosedLoopPoint, TrainEvent};
use crate::TrainError;

use super::env::TrainingEnv;
use super::nets::{normal, to_actions, Actor, Encoded, Encoder, Value};
use super::{named, CurveLog, LoopOutput};

/// Trains PPO; returns the actor's and value head's tensors, the curve and the transitions
/// collected. Each iteration rolls every episode out whole (`episode_steps`), so the value after
/// the time limit bootstraps the last step.
pub fn train(
    profile: &Profile,
    seed: u64,
    train: &TrainScenes,
    validate: &mut dyn FnMut(&nn::VarStore) -> ClosedLoopPoint,
    encoder: &Encoder<'_>,
    mut on_event: impl FnMut(TrainEvent<'_>),
) -> Result<LoopOutput, TrainError> {
    let c = &profile.rl;
    let settings = profile.settings(Method::Ppo).clone();
    let device = encoder.device;
    tch::manual_seed(mix_seed(&[seed, Method::Ppo as u64, 0x72_6c]) as i64);
    let mut rng = Rng::new(mix_seed(&[seed, Method::Ppo as u64, 0x70_706f]));
    let width = encoder.width();
    let vs = nn::VarStore::new(device);
    let actor = Actor::new(&(vs.root() / "actor"), width, c.hidden, c.residual_actor, c.log_std0);
    let value = Value::new(&(vs.root() / "critic" / "value"), width, c.hidden);
    let mut opt = nn::Adam::default().build(&vs, settings.lr).map_err(|e| TrainError::Torch(e.to_string()))?;
    let mut window = 0;
    let mut scenes = train.window(0)?;
    let mut env = TrainingEnv::for_training(&scenes, profile, seed, 0)?;
    let dt = env.dt_s(0);
    let n = env.len();
    let per_iteration = n * c.episode_steps;
    let iterations = settings.steps.div_ceil(per_iteration).max(1);

    let mut log = CurveLog::new();
    log.add(0, validate(&vs), &mut on_event);
    let mut collected = 0usize;
    for it in 0..iterations {
        opt.set_lr(lr_at(it, iterations, settings.lr, settings.lr_end));
        let k = train.window_at(collected, settings.steps);
        if k != window {
            window = k;
            // The episodes borrow the window's scenes: they end before the next window loads.
            drop(env);
            scenes = train.window(k)?;
            env = TrainingEnv::for_training(&scenes, profile, seed, k)?;
        }
        env.restart_all();
        let mut states: Vec<Encoded> = Vec::with_capacity(c.episode_steps);
        let (mut zs, mut log_pis, mut values) = (vec![], vec![], vec![]);
        let mut rewards: Vec<Vec<f64>> = Vec::with_capacity(c.episode_steps); // [T][N]
        let mut state = encoder.encode(&env.inputs(), dt);
        for _ in 0..c.episode_steps {
            let (z, log_pi, v) = tch::no_grad(|| {
                let (mean, log_std) = actor.dist(&state);
                let z = &mean + log_std.exp() * normal(&mut rng, &[n as i64, 2], device);
                let lp = gaussian_log_prob(&z, &mean, &log_std);
                (z, lp, value.v(&state))
            });
            let out = env.step(&to_actions(&z.tanh()));
            rewards.push(out.iter().map(|o| o.reward.value).collect());
            zs.push(z);
            log_pis.push(log_pi);
            values.push(v);
            states.push(state);
            state = encoder.encode(&env.inputs(), dt);
        }
        collected += per_iteration;
        let last_value = tch::no_grad(|| value.v(&state));
        values.push(last_value);
        // [T + 1, N] values → per episode GAE.
        let v_all: Vec<f32> =
            Vec::try_from(Tensor::stack(&values, 0).to_device(tch::Device::Cpu).contiguous().view([-1]))
                .map_err(|e: tch::TchError| TrainError::Torch(e.to_string()))?;
        let steps = c.episode_steps;
        let mut adv = vec![0f32; steps * n];
        let mut ret = vec![0f32; steps * n];
        for k in 0..n {
            let vk: Vec<f64> = (0..=steps).map(|t| v_all[t * n + k] as f64).collect();
            let rk: Vec<f64> = rewards.iter().map(|r| r[k]).collect();
            let a = gae(&rk, &vec![false; steps], &vk, c.gamma, c.gae_lambda);
            for t in 0..steps {
                adv[t * n + k] = a[t] as f32;
                ret[t * n + k] = (a[t] + vk[t]) as f32;
            }
        }
        let adv = Tensor::from_slice(&adv).to_device(device);
        let adv = (&adv - adv.mean(Kind::Float)) / (adv.std(true) + 1e-8);
        let ret = Tensor::from_slice(&ret).to_device(device);
        let refs: Vec<&Encoded> = states.iter().collect();
        let batch = Encoded::cat(&refs);
        let z_all = Tensor::cat(&zs, 0);
        let lp_all = Tensor::cat(&log_pis, 0);
        let total = (steps * n) as i64;
        for _ in 0..c.ppo_epochs {
            let mut order: Vec<i64> = (0..total).collect();
            for i in (1..order.len()).rev() {
                order.swap(i, rng.below(i + 1));
            }
            for chunk in order.chunks(c.ppo_minibatch.max(1)) {
                let idx = Tensor::from_slice(chunk).to_device(device);
                let s = batch.select(&idx);
                let (mean, log_std) = actor.dist(&s);
                let lp = gaussian_log_prob(&z_all.index_select(0, &idx), &mean, &log_std);
                let policy_loss =
                    ppo_clip_loss(&lp, &lp_all.index_select(0, &idx), &adv.index_select(0, &idx), c.ppo_clip);
                let value_loss = (value.v(&s) - ret.index_select(0, &idx)).square().mean(Kind::Float);
                let loss = policy_loss + value_loss * c.value_weight;
                opt.backward_step(&loss);
                let l = loss.double_value(&[]);
                if !l.is_finite() {
                    return Err(TrainError::Diverged { step: collected, loss: l });
                }
                log.losses.push(l);
            }
        }
        on_event(TrainEvent::Step { done: collected.min(settings.steps), loss: *log.losses.last().unwrap_or(&0.0) });
        let crossed = (collected - per_iteration) / c.eval_every.max(1) < collected / c.eval_every.max(1);
        if crossed || it + 1 == iterations {
            log.add(collected, validate(&vs), &mut on_event);
        }
    }
    Ok((named(&vs, ""), log.curve, collected))
}
