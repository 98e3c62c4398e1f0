//! SAC, SAC-ExKL and SAC-ImKL on encoded transitions.

use crate::data::TrainScenes;
use scenarios::rng::{mix_seed, Rng};
use tch::nn::{self, OptimizerConfig};
use tch::{Kind, Reduction, Tensor};

use crate::profile::lr_at;
use crate::profile::{Method, Profile};
use crate::rl_losses::{
    actor_loss, entropy_tuning_loss, exkl_reward, gaussian_kl, imkl_target, sac_target, squashed_log_prob, ImKl,
};
use crate::validation::{ClosedLoopPoint, TrainEvent};
use crate::TrainError;

use super::env::TrainingEnv;
use super::nets::{normal, polyak, sample_squashed, to_actions, Actor, Encoded, Encoder, TwinQ};
use super::{named, CurveLog, LoopOutput};

/// Encoded transitions, oldest overwritten first.
struct Replay {
    s: Tensor,
    s_prior: Tensor,
    next: Tensor,
    next_prior: Tensor,
    action: Tensor,
    reward: Tensor,
    len: usize,
    at: usize,
}

impl Replay {
    fn new(capacity: usize, width: i64, device: tch::Device) -> Self {
        let c = capacity as i64;
        let z = |shape: &[i64]| Tensor::zeros(shape, (Kind::Float, device));
        Replay {
            s: z(&[c, width]),
            s_prior: z(&[c, 2]),
            next: z(&[c, width]),
            next_prior: z(&[c, 2]),
            action: z(&[c, 2]),
            reward: z(&[c]),
            len: 0,
            at: 0,
        }
    }

    fn capacity(&self) -> usize {
        self.reward.size()[0] as usize
    }

    /// Appends the rows of one collection step, as (at most two) block copies around the end of
    /// the ring.
    fn push(&mut self, s: &Encoded, next: &Encoded, action: &Tensor, reward: &Tensor) {
        let (n, capacity) = (action.size()[0] as usize, self.capacity());
        let mut done = 0;
        while done < n {
            let rows = (n - done).min(capacity - self.at);
            let (to, from, len) = (self.at as i64, done as i64, rows as i64);
            for (dst, src) in [
                (&self.s, &s.features),
                (&self.s_prior, &s.prior_mean),
                (&self.next, &next.features),
                (&self.next_prior, &next.prior_mean),
                (&self.action, action),
                (&self.reward, reward),
            ] {
                dst.narrow(0, to, len).copy_(&src.narrow(0, from, len));
            }
            done += rows;
            self.at = (self.at + rows) % capacity;
            self.len = (self.len + rows).min(capacity);
        }
    }

    fn sample(&self, rng: &mut Rng, n: usize) -> (Encoded, Encoded, Tensor, Tensor) {
        let idx: Vec<i64> = (0..n).map(|_| rng.below(self.len) as i64).collect();
        let idx = Tensor::from_slice(&idx).to_device(self.reward.device());
        (
            Encoded { features: self.s.index_select(0, &idx), prior_mean: self.s_prior.index_select(0, &idx) },
            Encoded { features: self.next.index_select(0, &idx), prior_mean: self.next_prior.index_select(0, &idx) },
            self.action.index_select(0, &idx),
            self.reward.index_select(0, &idx),
        )
    }
}

/// Trains `method` (SAC, SAC-ExKL or SAC-ImKL); returns the actor's and critics' tensors, the
/// curve and the transitions collected.
pub fn train(
    method: Method,
    profile: &Profile,
    seed: u64,
    train: &TrainScenes,
    validate: &mut dyn FnMut(&nn::VarStore) -> ClosedLoopPoint,
    encoder: &Encoder<'_>,
    mut on_event: impl FnMut(TrainEvent<'_>),
) -> Result<LoopOutput, TrainError> {
    let c = &profile.rl;
    let settings = profile.settings(method).clone();
    let device = encoder.device;
    tch::manual_seed(mix_seed(&[seed, method as u64, 0x72_6c]) as i64);
    let mut rng = Rng::new(mix_seed(&[seed, method as u64, 0x73_6163]));
    let width = encoder.width();
    let actor_vs = nn::VarStore::new(device);
    let actor = Actor::new(&(actor_vs.root() / "actor"), width, c.hidden, c.residual_actor, c.log_std0);
    let critic_vs = nn::VarStore::new(device);
    let critic = TwinQ::new(&(critic_vs.root() / "critic"), width, c.hidden);
    let mut target_vs = nn::VarStore::new(device);
    let target = TwinQ::new(&(target_vs.root() / "critic"), width, c.hidden);
    target_vs.copy(&critic_vs).map_err(|e| TrainError::Torch(e.to_string()))?;
    target_vs.freeze();
    let alpha_vs = nn::VarStore::new(device);
    let log_alpha = alpha_vs.root().var("log_alpha", &[1], nn::Init::Const(c.initial_temperature.ln()));
    let torch = |e: tch::TchError| TrainError::Torch(e.to_string());
    let mut actor_opt = nn::Adam::default().build(&actor_vs, settings.lr).map_err(torch)?;
    let mut critic_opt = nn::Adam::default().build(&critic_vs, settings.lr).map_err(torch)?;
    let mut alpha_opt = nn::Adam::default().build(&alpha_vs, settings.lr).map_err(torch)?;
    let imkl = ImKl { tau: c.imkl_tau, alpha: c.imkl_alpha, log_pi0_clip: c.imkl_log_pi0_clip };
    let mut window = 0;
    let mut scenes = train.window(0)?;
    let mut env = TrainingEnv::for_training(&scenes, profile, seed, 0)?;
    let mut replay = Replay::new(c.buffer.min(settings.steps.max(1)), width, device);
    let dt = env.dt_s(0);
    let log_std0 = |n: i64| Tensor::full([n, 2], c.log_std0, (Kind::Float, device));

    let mut log = CurveLog::new();
    log.add(0, validate(&actor_vs), &mut on_event);
    let mut state = encoder.encode(&env.inputs(), dt);
    let (mut collected, mut owed_updates, mut updates) = (0usize, 0f64, 0usize);
    let total_updates = (settings.steps * c.training_intensity / c.batch).max(1);
    while collected < settings.steps {
        let k = train.window_at(collected, settings.steps);
        if k != window {
            // The next window of a streamed split: fresh episodes on its scenes (the replay
            // buffer keeps the transitions of the earlier ones).
            window = k;
            // The episodes borrow the window's scenes: they end before the next window loads.
            drop(env);
            scenes = train.window(k)?;
            env = TrainingEnv::for_training(&scenes, profile, seed, k)?;
            state = encoder.encode(&env.inputs(), dt);
        }
        let n = env.len() as i64;
        let (action, kl) = tch::no_grad(|| {
            let (mean, log_std) = actor.dist(&state);
            let (a, _, _) = sample_squashed(&mean, &log_std, &normal(&mut rng, &[n, 2], device));
            (a, gaussian_kl(&mean, &log_std, &state.prior_mean, &log_std0(n)))
        });
        let out = env.step(&to_actions(&action));
        let r: Vec<f32> = out.iter().map(|t| t.reward.value as f32).collect();
        let mut reward = Tensor::from_slice(&r).to_device(device);
        if method == Method::SacExkl {
            reward = exkl_reward(&reward, &kl, c.exkl_alpha);
        }
        let next = encoder.encode(&env.inputs(), dt);
        replay.push(&state, &next, &action, &reward);
        let ended: Vec<bool> = out.iter().map(|t| t.ended).collect();
        state = if ended.iter().any(|e| *e) {
            env.restart_ended(&ended);
            let fresh = encoder.encode(&env.inputs(), dt);
            let keep: Vec<f32> = ended.iter().map(|e| if *e { 0.0 } else { 1.0 }).collect();
            let keep = Tensor::from_slice(&keep).to_device(device).unsqueeze(1);
            Encoded {
                features: &next.features * &keep + &fresh.features * (-&keep + 1.0),
                prior_mean: &next.prior_mean * &keep + &fresh.prior_mean * (-&keep + 1.0),
            }
        } else {
            next
        };
        let before = collected;
        collected += out.len();
        if collected >= c.learning_starts {
            owed_updates += (out.len() * c.training_intensity) as f64 / c.batch as f64;
        }
        while owed_updates >= 1.0 && replay.len >= c.batch.min(replay.capacity()) {
            owed_updates -= 1.0;
            let lr = lr_at(updates, total_updates, settings.lr, settings.lr_end);
            actor_opt.set_lr(lr);
            critic_opt.set_lr(lr);
            let (s, s2, a, r) = replay.sample(&mut rng, c.batch);
            let b = c.batch as i64;
            let temperature = if method == Method::SacImkl { imkl.tau } else { log_alpha.exp().double_value(&[0]) };
            let y = tch::no_grad(|| {
                let (m2, ls2) = actor.dist(&s2);
                let (a2, _, lp2) = sample_squashed(&m2, &ls2, &normal(&mut rng, &[b, 2], device));
                let (t1, t2) = target.q(&s2, &a2);
                let done = Tensor::zeros([b], (Kind::Float, device));
                if method == Method::SacImkl {
                    let lp0 = squashed_log_prob(&a, &s.prior_mean, &log_std0(b));
                    imkl_target(&r, &done, &lp0, &t1, &t2, &lp2, c.gamma, imkl)
                } else {
                    sac_target(&r, &done, &t1, &t2, &lp2, c.gamma, temperature)
                }
            });
            let (q1, q2) = critic.q(&s, &a);
            let critic_loss = q1.huber_loss(&y, Reduction::Mean, 1.0) + q2.huber_loss(&y, Reduction::Mean, 1.0);
            critic_opt.backward_step(&critic_loss);
            let (m, ls) = actor.dist(&s);
            let (an, _, lp) = sample_squashed(&m, &ls, &normal(&mut rng, &[b, 2], device));
            let (q1, q2) = critic.q(&s, &an);
            actor_opt.backward_step(&actor_loss(&lp, &q1, &q2, temperature));
            if method != Method::SacImkl {
                alpha_opt.backward_step(&entropy_tuning_loss(&log_alpha, &lp, c.target_entropy));
            }
            polyak(&target_vs, &critic_vs, c.polyak);
            let l = critic_loss.double_value(&[]);
            if !l.is_finite() {
                return Err(TrainError::Diverged { step: collected, loss: l });
            }
            log.losses.push(l);
            updates += 1;
            on_event(TrainEvent::Step { done: collected.min(settings.steps), loss: l });
        }
        let crossed = |k: usize| before / k < collected / k;
        if crossed(c.eval_every.max(1)) || collected >= settings.steps {
            log.add(collected, validate(&actor_vs), &mut on_event);
        }
    }
    let mut tensors = named(&actor_vs, "");
    tensors.extend(named(&critic_vs, ""));
    tensors.push(("temperature.log_alpha".into(), log_alpha.detach().copy()));
    Ok((tensors, log.curve, collected))
}
