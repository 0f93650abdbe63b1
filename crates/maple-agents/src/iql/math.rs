//! IQL's formulas as pure functions over slices, each with its analytic gradient: the expectile
//! loss of the value step, the advantage weights of the actor step, the state-independent
//! diagonal Gaussian's log-density and its backward, the clamp of `log σ`, and the cosine decay
//! of the actor's learning rate.

use maple_nn::HALF_LN_2PI;

/// The expectile regression loss `L = mean_i |τ − 1[u_i < 0]|·u_i²` (IQLo `critic.py::loss`,
/// `u = min_k Q̄_k(s, a) − V(s)`), with `∂L/∂u_i = 2·|τ − 1[u_i < 0]|·u_i / n` written into
/// `du`. Positive residuals weigh `τ`, negative ones `1 − τ`, so the minimiser over a constant
/// is the `τ`-expectile. Returns 0 (and writes nothing) for an empty `u`.
pub fn expectile_loss(u: &[f32], tau: f32, du: &mut [f32]) -> f32 {
    let n = u.len();
    if n == 0 {
        return 0.0;
    }
    let inv_n = 1.0 / n as f32;
    let mut sum = 0.0f64;
    for (d, &x) in du[..n].iter_mut().zip(u) {
        let w = if x < 0.0 { 1.0 - tau } else { tau };
        sum += (w * x * x) as f64;
        *d = 2.0 * w * x * inv_n;
    }
    (sum / n as f64) as f32
}

/// The advantage weights of IQL's actor, `w_i = min(exp(β·adv_i), max_weight)` (IQLo
/// `actor.py::update`, `exp_a = minimum(exp(adv·temperature), 100)`), into `out`. They are
/// constants of the actor loss (no gradient flows into the value or the critics).
pub fn advantage_weights(adv: &[f32], beta: f32, max_weight: f32, out: &mut [f32]) {
    for (w, &a) in out[..adv.len()].iter_mut().zip(adv) {
        *w = (beta * a).exp().min(max_weight);
    }
}

/// `log σ` clamped to `[lo, hi]` into `log_std`, and 1 where the raw value was inside the
/// interval (the clamp passes the gradient), 0 where it was clamped, into `pass`.
pub fn clamp_log_std(raw: &[f32], lo: f32, hi: f32, log_std: &mut [f32], pass: &mut [f32]) {
    for j in 0..raw.len() {
        let x = raw[j];
        log_std[j] = x.clamp(lo, hi);
        pass[j] = if (lo..=hi).contains(&x) { 1.0 } else { 0.0 };
    }
}

/// The diagonal Gaussian log-density of `action[n, A]` under `N(mean[n, A], diag σ²)` with the
/// state-independent `log_std[A]` (already clamped), summed over the action dimensions:
/// `logp_i = Σ_j [−½ z_ij² − log σ_j − ½ ln 2π]`, `z_ij = (a_ij − μ_ij) / σ_j`. `n` is
/// `logp.len()`.
pub fn gaussian_log_prob(mean: &[f32], log_std: &[f32], action: &[f32], logp: &mut [f32]) {
    let d = log_std.len();
    let rows = mean.chunks_exact(d).zip(action.chunks_exact(d));
    for (lp, (mu, a)) in logp.iter_mut().zip(rows) {
        let mut s = 0.0f32;
        for ((&mu, &a), &ls) in mu.iter().zip(a).zip(log_std) {
            let z = (a - mu) * (-ls).exp();
            s += -0.5 * z * z - ls - HALF_LN_2PI;
        }
        *lp = s;
    }
}

/// The backward of [`gaussian_log_prob`] for `L = Σ_i dlogp_i·logp_i`: `∂L/∂μ_ij = dlogp_i·z_ij/σ_j`
/// into `dmean[n, A]` and `∂L/∂log σ_j = Σ_i dlogp_i·(z_ij² − 1)` into `dlog_std[A]` (both
/// overwritten; the clamp's mask is the caller's).
pub fn gaussian_log_prob_backward(
    mean: &[f32],
    log_std: &[f32],
    action: &[f32],
    dlogp: &[f32],
    dmean: &mut [f32],
    dlog_std: &mut [f32],
) {
    let d = log_std.len();
    dlog_std[..d].fill(0.0);
    for (i, &g) in dlogp.iter().enumerate() {
        for j in 0..d {
            let k = i * d + j;
            let inv_std = (-log_std[j]).exp();
            let z = (action[k] - mean[k]) * inv_std;
            dmean[k] = g * z * inv_std;
            dlog_std[j] += g * (z * z - 1.0);
        }
    }
}

pub use crate::sac_core::cosine_lr;
