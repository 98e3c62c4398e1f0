//! The objectives of the RL planners of the SoftCTRL paper, as functions of tensors, so that
//! each can be checked against its formula on hand-made batches. Actions live in [-1, 1]² (steer,
//! accel) and policies are squashed diagonal Gaussians: a = tanh(z), z ~ N(μ, σ²).
//!
//! - SAC: critic target y = r + γ(1 − d)[min_j Q̄_j(s', a') − τ ln π(a'|s')], a' ~ π(·|s').
//! - SAC-ExKL: SAC on the shaped reward r − α·KL(π(·|s) ‖ π0(·|s)), the KL of the two Gaussians
//!   (before squashing) in closed form.
//! - SAC-ImKL: y = r + α·τ·ln π0(a|s) + γ(1 − d)[min_j Q̄_j(s', a') − τ ln π(a'|s')]; with the
//!   paper's re-parameterisation w_H = (1 − α)·τ and w_KL = α·τ. With α = 0 it is SAC's target.
//!   The paper leaves open whether ln π0 is bounded; Munchausen RL and SoftCTRL's code clip it
//!   to [l0, 0] (l0 = −1): [`ImKl::log_pi0_clip`] says which, `None` for the plain formula.
//! - PPO: the clipped surrogate −E[min(ρ·A, clip(ρ, 1 − ε, 1 + ε)·A)], ρ = π(a|s)/π_old(a|s),
//!   with advantages from GAE(γ, λ).

use tch::{Kind, Tensor};

/// ln N(x; μ, σ²) summed over the last dimension.
pub fn gaussian_log_prob(x: &Tensor, mean: &Tensor, log_std: &Tensor) -> Tensor {
    let var = (log_std * 2.0).exp();
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    ((x - mean).square() / var * -0.5 - log_std - 0.5 * ln2pi).sum_dim_intlist(-1, false, Kind::Float)
}

/// ln π(a) of a squashed Gaussian at the action a = tanh(z): ln N(z) − Σ ln(1 − a² + ε).
/// `a` is clipped to ±(1 − 1e−6) before atanh, as RLlib does.
pub fn squashed_log_prob(a: &Tensor, mean: &Tensor, log_std: &Tensor) -> Tensor {
    let a = a.clamp(-1.0 + 1e-6, 1.0 - 1e-6);
    let z: Tensor = ((&a + 1.0) / (-&a + 1.0)).log() * 0.5;
    gaussian_log_prob(&z, mean, log_std) - (-a.square() + (1.0 + 1e-6)).log().sum_dim_intlist(-1, false, Kind::Float)
}

/// KL(N(μ, σ²) ‖ N(μ0, σ0²)) of diagonal Gaussians, summed over the last dimension.
pub fn gaussian_kl(mean: &Tensor, log_std: &Tensor, mean0: &Tensor, log_std0: &Tensor) -> Tensor {
    let var = (log_std * 2.0).exp();
    let var0 = (log_std0 * 2.0).exp();
    (log_std0 - log_std + (var + (mean - mean0).square()) / (var0 * 2.0) - 0.5).sum_dim_intlist(-1, false, Kind::Float)
}

/// SAC's critic target: r + γ(1 − done)[min(q1', q2') − τ·ln π(a'|s')].
pub fn sac_target(
    reward: &Tensor,
    done: &Tensor,
    next_q1: &Tensor,
    next_q2: &Tensor,
    next_log_pi: &Tensor,
    gamma: f64,
    temperature: f64,
) -> Tensor {
    reward + (1.0 - done) * gamma * (next_q1.minimum(next_q2) - next_log_pi * temperature)
}

/// SAC-ExKL's shaped reward: r − α·KL(π ‖ π0).
pub fn exkl_reward(reward: &Tensor, kl: &Tensor, alpha: f64) -> Tensor {
    reward - kl * alpha
}

/// The coefficients of SAC-ImKL.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImKl {
    /// Total temperature τ (the paper's 1.2).
    pub tau: f64,
    /// Share of τ given to the KL term, α (the paper's 0.4; no entropy tuning).
    pub alpha: f64,
    /// Bounds of ln π0 as [l0, 0] (Munchausen RL; l0 = −1 in SoftCTRL's code), or `None`.
    pub log_pi0_clip: Option<f64>,
}

impl ImKl {
    /// From the paper's re-parameterisation: w_H = (1 − α)·τ, w_KL = α·τ.
    pub fn from_weights(w_entropy: f64, w_kl: f64, log_pi0_clip: Option<f64>) -> Self {
        let tau = w_entropy + w_kl;
        ImKl { tau, alpha: if tau > 0.0 { w_kl / tau } else { 0.0 }, log_pi0_clip }
    }
    /// Weight of the entropy term, (1 − α)·τ.
    pub fn w_entropy(&self) -> f64 {
        (1.0 - self.alpha) * self.tau
    }
    /// Weight of the KL term, α·τ.
    pub fn w_kl(&self) -> f64 {
        self.alpha * self.tau
    }
}

/// SAC-ImKL's critic target: r + α·τ·ln π0(a|s) + γ(1 − done)[min(q1', q2') − τ·ln π(a'|s')],
/// with ln π0 bounded to [l0, 0] where [`ImKl::log_pi0_clip`] says so.
#[allow(clippy::too_many_arguments)]
pub fn imkl_target(
    reward: &Tensor,
    done: &Tensor,
    log_pi0: &Tensor,
    next_q1: &Tensor,
    next_q2: &Tensor,
    next_log_pi: &Tensor,
    gamma: f64,
    c: ImKl,
) -> Tensor {
    let bonus = match c.log_pi0_clip {
        Some(l0) => log_pi0.clamp(l0, 0.0),
        None => log_pi0.shallow_clone(),
    };
    sac_target(reward, done, next_q1, next_q2, next_log_pi, gamma, c.tau) + bonus * (c.alpha * c.tau)
}

/// SAC's actor loss: mean(τ·ln π(ã|s) − min(q1, q2)(s, ã)).
pub fn actor_loss(log_pi: &Tensor, q1: &Tensor, q2: &Tensor, temperature: f64) -> Tensor {
    (log_pi * temperature - q1.minimum(q2)).mean(Kind::Float)
}

/// SAC's automatic entropy tuning loss of ln α: −mean(ln α·(ln π + target entropy)), with
/// ln π treated as a constant.
pub fn entropy_tuning_loss(log_alpha: &Tensor, log_pi: &Tensor, target_entropy: f64) -> Tensor {
    -(log_alpha * (log_pi.detach() + target_entropy)).mean(Kind::Float)
}

/// PPO's clipped surrogate loss (to minimise): −mean(min(ρ·A, clip(ρ, 1 − ε, 1 + ε)·A)).
pub fn ppo_clip_loss(log_pi: &Tensor, old_log_pi: &Tensor, advantage: &Tensor, clip: f64) -> Tensor {
    let ratio = (log_pi - old_log_pi).exp();
    let clipped = ratio.clamp(1.0 - clip, 1.0 + clip);
    -(&ratio * advantage).minimum(&(clipped * advantage)).mean(Kind::Float)
}

/// Generalised advantage estimates of one trajectory (plain values, last step first):
/// δ_t = r_t + γ(1 − d_t)V_{t+1} − V_t, A_t = δ_t + γλ(1 − d_t)A_{t+1}. `values` has one more
/// entry than `rewards` (the bootstrap value after the last step).
pub fn gae(rewards: &[f64], dones: &[bool], values: &[f64], gamma: f64, lambda: f64) -> Vec<f64> {
    assert_eq!(values.len(), rewards.len() + 1);
    let mut adv = vec![0.0; rewards.len()];
    let mut next = 0.0;
    for t in (0..rewards.len()).rev() {
        let live = if dones[t] { 0.0 } else { 1.0 };
        let delta = rewards[t] + gamma * live * values[t + 1] - values[t];
        next = delta + gamma * lambda * live * next;
        adv[t] = next;
    }
    adv
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn t(v: &[f64]) -> Tensor {
        Tensor::from_slice(v).to_kind(Kind::Float).to_device(Device::Cpu)
    }
    fn t2(v: &[[f64; 2]]) -> Tensor {
        let flat: Vec<f64> = v.iter().flatten().copied().collect();
        t(&flat).view([v.len() as i64, 2])
    }
    fn vals(x: &Tensor) -> Vec<f64> {
        Vec::<f64>::try_from(x.to_kind(Kind::Double).flatten(0, -1)).unwrap()
    }
    fn close(a: &[f64], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < tol, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn imkl_target_is_the_formula_and_sac_at_alpha_zero() {
        let r = t(&[-1.0, -3.5, 0.0]);
        let done = t(&[0.0, 1.0, 0.0]);
        let lp0 = t(&[-0.2, -2.5, 0.7]);
        let (q1, q2) = (t(&[5.0, 2.0, -1.0]), t(&[4.0, 3.0, -2.0]));
        let lpi = t(&[0.3, -0.1, 1.1]);
        let (gamma, c) = (0.8, ImKl { tau: 1.2, alpha: 0.4, log_pi0_clip: None });
        let got = vals(&imkl_target(&r, &done, &lp0, &q1, &q2, &lpi, gamma, c));
        // By hand: r + α·τ·lnπ0 + γ(1 − d)(min q − τ·lnπ).
        let want = [
            -1.0 + 0.48 * -0.2 + 0.8 * (4.0 - 1.2 * 0.3),
            -3.5 + 0.48 * -2.5,
            0.0 + 0.48 * 0.7 + 0.8 * (-2.0 - 1.2 * 1.1),
        ];
        close(&got, &want, 1e-5);
        // Clipped to [−1, 0] as Munchausen RL.
        let clipped =
            vals(&imkl_target(&r, &done, &lp0, &q1, &q2, &lpi, gamma, ImKl { log_pi0_clip: Some(-1.0), ..c }));
        close(&clipped, &[want[0], -3.5 - 0.48, want[2] - 0.48 * 0.7], 1e-5);
        // α = 0: SAC's target with temperature τ.
        let zero = ImKl { alpha: 0.0, ..c };
        close(
            &vals(&imkl_target(&r, &done, &lp0, &q1, &q2, &lpi, gamma, zero)),
            &vals(&sac_target(&r, &done, &q1, &q2, &lpi, gamma, 1.2)),
            1e-6,
        );
        // The paper's weights.
        let w = ImKl::from_weights(0.72, 0.48, None);
        assert!((w.tau - 1.2).abs() < 1e-12 && (w.alpha - 0.4).abs() < 1e-12);
        assert!((c.w_entropy() - 0.72).abs() < 1e-12 && (c.w_kl() - 0.48).abs() < 1e-12);
    }

    #[test]
    fn exkl_uses_the_closed_form_gaussian_kl() {
        let (m, ls) = (t2(&[[0.3, -0.2], [0.0, 0.0]]), t2(&[[-1.0, -1.5], [-1.5, -1.5]]));
        let (m0, ls0) = (t2(&[[0.1, 0.4], [0.0, 0.0]]), t2(&[[-1.5, -1.5], [-1.5, -1.5]]));
        let kl = vals(&gaussian_kl(&m, &ls, &m0, &ls0));
        // Per dimension: ln(σ0/σ) + (σ² + (μ − μ0)²)/(2σ0²) − ½.
        let one = |mu: f64, lsd: f64, mu0: f64, lsd0: f64| {
            let (s, s0) = (f64::exp(lsd), f64::exp(lsd0));
            (s0 / s).ln() + (s * s + (mu - mu0).powi(2)) / (2.0 * s0 * s0) - 0.5
        };
        close(&kl, &[one(0.3, -1.0, 0.1, -1.5) + one(-0.2, -1.5, 0.4, -1.5), 0.0], 1e-5);
        // A Monte-Carlo estimate agrees: E_π[ln π − ln π0].
        tch::manual_seed(3);
        let z = Tensor::randn([200_000, 2], (Kind::Float, Device::Cpu)) * ls.get(0).exp() + m.get(0);
        let mc = (gaussian_log_prob(&z, &m.get(0), &ls.get(0)) - gaussian_log_prob(&z, &m0.get(0), &ls0.get(0)))
            .mean(Kind::Float)
            .double_value(&[]);
        assert!((mc - kl[0]).abs() < 0.02 * kl[0].max(1.0), "{mc} vs {}", kl[0]);
        let shaped = vals(&exkl_reward(&t(&[-2.0, -1.0]), &t(&kl), 0.3));
        close(&shaped, &[-2.0 - 0.3 * kl[0], -1.0], 1e-5);
    }

    #[test]
    fn squashed_log_prob_is_the_change_of_variables() {
        // At a = tanh(z): ln π(a) = ln N(z) − Σ ln(1 − tanh(z)²).
        let (m, ls) = (t2(&[[0.2, -0.4]]), t2(&[[-1.5, -1.0]]));
        let z = t2(&[[0.5, -0.9]]);
        let a = z.tanh();
        let want = vals(&gaussian_log_prob(&z, &m, &ls))[0]
            - [0.5f64, -0.9].iter().map(|v| (1.0 - v.tanh().powi(2) + 1e-6).ln()).sum::<f64>();
        close(&vals(&squashed_log_prob(&a, &m, &ls)), &[want], 1e-4);
    }

    #[test]
    fn ppo_clips_the_ratio_on_the_side_of_the_advantage() {
        let old = t(&[0.0, 0.0, 0.0, 0.0]);
        // Ratios e^0.5 ≈ 1.65, e^-0.5 ≈ 0.61, 1.1, 0.95.
        let new = t(&[0.5, -0.5, 1.1f64.ln(), 0.95f64.ln()]);
        let adv = t(&[1.0, -1.0, -2.0, 3.0]);
        let got = vals(&ppo_clip_loss(&new, &old, &adv, 0.2))[0];
        // min(ρA, clip(ρ)A): 1.2·1; min(−0.61, −0.8) = −0.8; min(−2.2, −2.2); min(2.85, 2.85).
        let want = -(1.2 - 0.8 - 2.2 + 2.85) / 4.0;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        // GAE with λ = 1 and no discount is the return minus the value.
        let a = gae(&[1.0, 2.0, 3.0], &[false, false, true], &[0.5, 0.5, 0.5, 9.0], 1.0, 1.0);
        close(&a, &[5.5, 4.5, 2.5], 1e-12);
        let a = gae(&[1.0, 1.0], &[false, false], &[0.0, 0.0, 2.0], 0.5, 0.0);
        close(&a, &[1.0, 2.0], 1e-12);
    }

    #[test]
    fn the_actor_and_entropy_losses() {
        let lp = t(&[0.5, -0.5]);
        let got = vals(&actor_loss(&lp, &t(&[1.0, 2.0]), &t(&[3.0, 0.0]), 0.9))[0];
        assert!((got - ((0.45 - 1.0) + (-0.45 - 0.0)) / 2.0).abs() < 1e-6);
        let log_alpha = t(&[0.2]).set_requires_grad(true);
        let loss = entropy_tuning_loss(&log_alpha, &lp, -2.0);
        loss.backward();
        // d/d ln α = −mean(ln π + H_target) = −((0.5 − 2) + (−0.5 − 2))/2 = 2.
        assert!((log_alpha.grad().double_value(&[0]) - 2.0).abs() < 1e-6);
    }
}
