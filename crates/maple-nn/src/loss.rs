//! Losses with their gradients, and the soft clamp that bounds learned log-variances.
//!
//! Every function returns the loss and writes the gradient with respect to its inputs, so a
//! caller can scale and chain it explicitly.

use crate::activation::{sigmoid, softplus};
use crate::heads::HALF_LN_2PI;

/// Mean squared error `Σ m (p − t)² / Σ m` over elements, with an optional 0/1 mask (`None` =
/// all elements). Writes `∂loss/∂p` into `dpred`. Returns 0 (and zero gradient) for an empty mask.
pub fn mse(pred: &[f32], target: &[f32], mask: Option<&[f32]>, dpred: &mut [f32]) -> f32 {
    let n: f64 = match mask {
        Some(m) => m.iter().map(|&x| x as f64).sum(),
        None => pred.len() as f64,
    };
    if n == 0.0 {
        dpred.fill(0.0);
        return 0.0;
    }
    let mut s = 0.0f64;
    for i in 0..pred.len() {
        let m = mask.map_or(1.0, |m| m[i]);
        let d = pred[i] - target[i];
        s += (m * d * d) as f64;
        dpred[i] = (2.0 * m as f64 * d as f64 / n) as f32;
    }
    (s / n) as f32
}

/// Exact Gaussian negative log-likelihood averaged over all `n·d` elements:
/// `mean(½[(μ − y)² e^{−lv} + lv + ln 2π])`. Writes `∂/∂μ` and `∂/∂lv`.
pub fn gaussian_nll(
    mu: &[f32],
    logvar: &[f32],
    y: &[f32],
    dmu: &mut [f32],
    dlogvar: &mut [f32],
) -> f32 {
    let n = mu.len() as f64;
    let mut s = 0.0f64;
    for i in 0..mu.len() {
        let inv = (-logvar[i]).exp();
        let e = mu[i] - y[i];
        s += (0.5 * (e * e * inv + logvar[i]) + HALF_LN_2PI) as f64;
        dmu[i] = (e as f64 * inv as f64 / n) as f32;
        dlogvar[i] = (0.5 * (1.0 - e * e * inv) as f64 / n) as f32;
    }
    (s / n) as f32
}

/// The dynamics-ensemble training loss of the reference code (MBPO/MOPO/MAPLE), for one member:
/// `mean((μ − y)² e^{−lv}) + mean(lv)` over its `n·d` elements (= 2·NLL − ln 2π). Writes
/// the gradients into `dmu` / `dlogvar` (overwriting them).
pub fn ensemble_nll(
    mu: &[f32],
    logvar: &[f32],
    y: &[f32],
    dmu: &mut [f32],
    dlogvar: &mut [f32],
) -> f32 {
    let n = mu.len() as f64;
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    for i in 0..mu.len() {
        let inv = (-logvar[i]).exp();
        let e = mu[i] - y[i];
        s1 += (e * e * inv) as f64;
        s2 += logvar[i] as f64;
        dmu[i] = (2.0 * e as f64 * inv as f64 / n) as f32;
        dlogvar[i] = ((1.0 - e * e * inv) as f64 / n) as f32;
    }
    ((s1 + s2) / n) as f32
}

/// Soft clamp of raw log-variances between learned bounds (per output dimension, shared by all
/// rows): `lv = min + softplus(max − softplus(max − raw) − min)`, as the reference ensembles do.
/// The result lies in `(min, max + softplus(min − max))`: the outer softplus can lift it above
/// `max` by at most `ln(1 + e^{min − max})` (≈ 4.5e−5 for the default bounds −10 and 0.5).
pub fn soft_clamp(raw: &[f32], max: &[f32], min: &[f32], out: &mut [f32]) {
    let d = max.len();
    for (i, (o, &x)) in out.iter_mut().zip(raw).enumerate() {
        let j = i % d;
        let upper = max[j] - softplus(max[j] - x);
        *o = min[j] + softplus(upper - min[j]);
    }
}

/// Backward of [`soft_clamp`]: writes `draw` and accumulates into `dmax`, `dmin`.
pub fn soft_clamp_backward(
    raw: &[f32],
    max: &[f32],
    min: &[f32],
    dout: &[f32],
    draw: &mut [f32],
    dmax: &mut [f32],
    dmin: &mut [f32],
) {
    let d = max.len();
    for i in 0..raw.len() {
        let j = i % d;
        let s_up = sigmoid(max[j] - raw[i]);
        let upper = max[j] - softplus(max[j] - raw[i]);
        let s_lo = sigmoid(upper - min[j]);
        let g = dout[i];
        // lv = min + softplus(upper − min): ∂lv/∂upper = s_lo, ∂lv/∂min = 1 − s_lo.
        // upper = max − softplus(max − raw): ∂upper/∂raw = s_up, ∂upper/∂max = 1 − s_up.
        draw[i] = g * s_lo * s_up;
        dmax[j] += g * s_lo * (1.0 - s_up);
        dmin[j] += g * (1.0 - s_lo);
    }
}
