//! Policy heads: the diagonal Gaussian, the tanh-squashed Gaussian (SAC's actor), and the
//! categorical distribution (PPO on discrete actions). Each has explicit forward and backward;
//! sampling takes the noise (`eps`) or an [`Rng`] explicitly.

// Rows and action dimensions are indexed together with the flat `[batch, dim]` layout.
#![allow(clippy::needless_range_loop)]

use crate::activation::softplus;
use maple_core::Rng;

/// `½·ln(2π)`.
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// Settings of the diagonal and tanh-squashed Gaussian heads.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GaussianHeadConfig {
    /// Lower clip of `log σ` (official MAPLE: −5; polixir: −20).
    pub log_std_min: f32,
    /// Upper clip of `log σ` (both references: 2).
    pub log_std_max: f32,
    /// Optional symmetric clip of `μ` before sampling (official MAPLE's "NeoRL trick": 9).
    pub mean_clip: Option<f32>,
}

/// Saved values of the last [`TanhGaussian::sample`] / [`DiagGaussian::sample`].
#[derive(Clone, Debug, Default)]
pub struct GaussianCache {
    batch: usize,
    dim: usize,
    /// Pre-squash sample `u = μ + σ ε`.
    u: Vec<f32>,
    /// `σ · ε` (= ∂u/∂log σ).
    std_eps: Vec<f32>,
    /// Squashed action `tanh(u)` (tanh head only).
    a: Vec<f32>,
    /// 1 where μ was inside its clip (gradient passes), else 0.
    mean_pass: Vec<f32>,
    /// 1 where log σ was inside its clip, else 0.
    ls_pass: Vec<f32>,
}

impl GaussianCache {
    /// A cache for up to `max_batch` rows of `dim` action dimensions.
    pub fn new(max_batch: usize, dim: usize) -> Self {
        let n = max_batch * dim;
        GaussianCache {
            batch: 0,
            dim,
            u: vec![0.0; n],
            std_eps: vec![0.0; n],
            a: vec![0.0; n],
            mean_pass: vec![0.0; n],
            ls_pass: vec![0.0; n],
        }
    }
    /// The pre-squash samples `u` of the last call, `[batch, dim]`.
    pub fn pre_squash(&self) -> &[f32] {
        &self.u[..self.batch * self.dim]
    }
}

fn clip_with_mask(x: f32, lo: f32, hi: f32) -> (f32, f32) {
    if x < lo {
        (lo, 0.0)
    } else if x > hi {
        (hi, 0.0)
    } else {
        (x, 1.0)
    }
}

/// `log(1 − tanh(u)²) = 2·(ln 2 − u − softplus(−2u))`, stable for large |u|.
#[inline]
pub fn log_one_minus_tanh_sq(u: f32) -> f32 {
    2.0 * (std::f32::consts::LN_2 - u - softplus(-2.0 * u))
}

/// The reparameterised diagonal Gaussian `u = μ + σ ε`, `σ = exp(clip(log σ))`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiagGaussian(pub GaussianHeadConfig);

impl DiagGaussian {
    /// Samples `u[batch, dim]` and its log-density `logp[batch]`; saves what backward needs.
    #[allow(clippy::too_many_arguments)]
    pub fn sample(
        &self,
        mean: &[f32],
        log_std: &[f32],
        eps: &[f32],
        batch: usize,
        u: &mut [f32],
        logp: &mut [f32],
        c: &mut GaussianCache,
    ) {
        gaussian_core(self.0, mean, log_std, eps, batch, c, logp);
        u[..batch * c.dim].copy_from_slice(&c.u[..batch * c.dim]);
    }

    /// Given `du[batch, dim]` and `dlogp[batch]` (either may be `None`), writes the gradients of
    /// the last sample with respect to `mean` and the raw `log_std` (overwriting).
    pub fn backward(
        &self,
        du: Option<&[f32]>,
        dlogp: Option<&[f32]>,
        c: &GaussianCache,
        dmean: &mut [f32],
        dlog_std: &mut [f32],
    ) {
        gaussian_core_backward(c, dlogp, |k, _| du.map_or(0.0, |g| g[k]), dmean, dlog_std);
    }

    /// Entropy of the Gaussian per row: `Σ_j (log σ_j + ½ + ½ ln 2π)`.
    pub fn entropy(&self, log_std: &[f32], batch: usize, dim: usize, out: &mut [f32]) {
        for i in 0..batch {
            out[i] = log_std[i * dim..(i + 1) * dim]
                .iter()
                .map(|&l| {
                    clip_with_mask(l, self.0.log_std_min, self.0.log_std_max).0 + 0.5 + HALF_LN_2PI
                })
                .sum();
        }
    }
}

/// The backward of [`gaussian_core`] shared by both heads: `gu(k, gl)` is `∂L/∂u` of entry `k`
/// given its row's `gl = ∂L/∂logp`; the Gaussian part `logp = Σ −½ε² − log σ − ½ln2π` with ε
/// fixed adds `∂logp/∂μ = 0`, `∂logp/∂logσ = −1`. Clipped inputs pass no gradient.
fn gaussian_core_backward(
    c: &GaussianCache,
    dlogp: Option<&[f32]>,
    gu: impl Fn(usize, f32) -> f32,
    dmean: &mut [f32],
    dlog_std: &mut [f32],
) {
    let (b, d) = (c.batch, c.dim);
    for i in 0..b {
        let gl = dlogp.map_or(0.0, |g| g[i]);
        for j in 0..d {
            let k = i * d + j;
            let g = gu(k, gl);
            dmean[k] = g * c.mean_pass[k];
            dlog_std[k] = (g * c.std_eps[k] - gl) * c.ls_pass[k];
        }
    }
}

fn gaussian_core(
    cfg: GaussianHeadConfig,
    mean: &[f32],
    log_std: &[f32],
    eps: &[f32],
    batch: usize,
    c: &mut GaussianCache,
    logp: &mut [f32],
) {
    let d = c.dim;
    assert!(batch * d <= c.u.len(), "GaussianCache too small");
    c.batch = batch;
    for i in 0..batch {
        let mut lp = 0.0f32;
        for j in 0..d {
            let k = i * d + j;
            let (mu, mp) = match cfg.mean_clip {
                Some(m) => clip_with_mask(mean[k], -m, m),
                None => (mean[k], 1.0),
            };
            let (ls, lpass) = clip_with_mask(log_std[k], cfg.log_std_min, cfg.log_std_max);
            let se = ls.exp() * eps[k];
            c.u[k] = mu + se;
            c.std_eps[k] = se;
            c.mean_pass[k] = mp;
            c.ls_pass[k] = lpass;
            lp += -0.5 * eps[k] * eps[k] - ls - HALF_LN_2PI;
        }
        logp[i] = lp;
    }
}

/// SAC's tanh-squashed Gaussian: `a = tanh(u)`, `u = μ + σ ε`, with
/// `log π(a) = Σ_j [log N(u_j; μ_j, σ_j) − log(1 − tanh(u_j)²)]`, the correction computed as
/// `2·(ln 2 − u − softplus(−2u))`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TanhGaussian(pub GaussianHeadConfig);

impl TanhGaussian {
    /// Samples `action[batch, dim]` and `logp[batch]` from `mean`, raw `log_std` and the noise
    /// `eps` (standard normal, supplied by the caller for reproducibility).
    #[allow(clippy::too_many_arguments)]
    pub fn sample(
        &self,
        mean: &[f32],
        log_std: &[f32],
        eps: &[f32],
        batch: usize,
        action: &mut [f32],
        logp: &mut [f32],
        c: &mut GaussianCache,
    ) {
        gaussian_core(self.0, mean, log_std, eps, batch, c, logp);
        let d = c.dim;
        for i in 0..batch {
            let mut corr = 0.0f32;
            for j in 0..d {
                let k = i * d + j;
                let u = c.u[k];
                let a = u.tanh();
                c.a[k] = a;
                action[k] = a;
                corr += log_one_minus_tanh_sq(u);
            }
            logp[i] -= corr;
        }
    }

    /// Given `daction[batch, dim]` and `dlogp[batch]` (either may be `None`), writes the
    /// gradients with respect to `mean` and the raw `log_std` of the last sample (overwriting).
    pub fn backward(
        &self,
        daction: Option<&[f32]>,
        dlogp: Option<&[f32]>,
        c: &GaussianCache,
        dmean: &mut [f32],
        dlog_std: &mut [f32],
    ) {
        let gu = |k: usize, gl: f32| {
            let a = c.a[k];
            let ga = daction.map_or(0.0, |g| g[k]);
            // ∂a/∂u = 1 − a²; −∂log(1 − tanh²u)/∂u = 2 tanh(u) = 2a.
            ga * (1.0 - a * a) + gl * 2.0 * a
        };
        gaussian_core_backward(c, dlogp, gu, dmean, dlog_std);
    }

    /// The deterministic action `tanh(clip(μ))` used for evaluation.
    pub fn deterministic(&self, mean: &[f32], out: &mut [f32]) {
        for (o, &m) in out.iter_mut().zip(mean) {
            let m = match self.0.mean_clip {
                Some(c) => m.clamp(-c, c),
                None => m,
            };
            *o = m.tanh();
        }
    }

    /// Log-density of given squashed actions (`|a| < 1`, clamped to `1 − 1e−6`) under the head
    /// with `mean` and raw `log_std`, per row. Used to record behaviour log-probabilities.
    pub fn log_prob(
        &self,
        mean: &[f32],
        log_std: &[f32],
        action: &[f32],
        batch: usize,
        dim: usize,
        out: &mut [f32],
    ) {
        for i in 0..batch {
            let mut lp = 0.0f32;
            for j in 0..dim {
                let k = i * dim + j;
                let mu = match self.0.mean_clip {
                    Some(c) => mean[k].clamp(-c, c),
                    None => mean[k],
                };
                let ls = log_std[k].clamp(self.0.log_std_min, self.0.log_std_max);
                let a = action[k].clamp(-1.0 + 1e-6, 1.0 - 1e-6);
                let u = a.atanh();
                let e = (u - mu) / ls.exp();
                lp += -0.5 * e * e - ls - HALF_LN_2PI - log_one_minus_tanh_sq(u);
            }
            out[i] = lp;
        }
    }
}

/// A categorical distribution over `k` actions from unnormalised logits.
#[derive(Clone, Debug, Default)]
pub struct Categorical {
    batch: usize,
    k: usize,
    /// `[batch, k]` log-probabilities of the last `forward`.
    logp: Vec<f32>,
}

impl Categorical {
    /// A head for up to `max_batch` rows of `k` actions.
    pub fn new(max_batch: usize, k: usize) -> Self {
        Categorical { batch: 0, k, logp: vec![0.0; max_batch * k] }
    }

    /// Computes log-softmax of `logits[batch, k]` (max-shifted).
    pub fn forward(&mut self, logits: &[f32], batch: usize) {
        let k = self.k;
        assert!(batch * k <= self.logp.len(), "Categorical: batch too large");
        self.batch = batch;
        for i in 0..batch {
            let row = &logits[i * k..(i + 1) * k];
            let m = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
            let lse = m + row.iter().map(|&x| (x - m).exp()).sum::<f32>().ln();
            for j in 0..k {
                self.logp[i * k + j] = row[j] - lse;
            }
        }
    }

    /// Log-probabilities `[batch, k]` of the last forward.
    pub fn log_probs(&self) -> &[f32] {
        &self.logp[..self.batch * self.k]
    }

    /// Log-probability of `action` in row `i`.
    pub fn log_prob(&self, i: usize, action: usize) -> f32 {
        self.logp[i * self.k + action]
    }

    /// Entropy `−Σ p log p` of row `i`.
    pub fn entropy(&self, i: usize) -> f32 {
        -self.logp[i * self.k..(i + 1) * self.k].iter().map(|&l| l.exp() * l).sum::<f32>()
    }

    /// Draws an action for row `i`.
    pub fn sample(&self, i: usize, rng: &mut Rng) -> usize {
        let row = &self.logp[i * self.k..(i + 1) * self.k];
        let mut u = rng.uniform();
        for (j, &l) in row.iter().enumerate() {
            u -= l.exp();
            if u < 0.0 {
                return j;
            }
        }
        self.k - 1
    }

    /// The most probable action of row `i` (lowest index on ties).
    pub fn argmax(&self, i: usize) -> usize {
        let row = &self.logp[i * self.k..(i + 1) * self.k];
        let mut best = 0;
        for j in 1..self.k {
            if row[j] > row[best] {
                best = j;
            }
        }
        best
    }

    /// Gradient with respect to the logits of `Σ_i dlogp[i]·log p(actions[i]) + dent[i]·H_i`,
    /// written into `dlogits[batch, k]`.
    pub fn backward(
        &self,
        actions: &[usize],
        dlogp: &[f32],
        dent: Option<&[f32]>,
        dlogits: &mut [f32],
    ) {
        let k = self.k;
        for i in 0..self.batch {
            let row = &self.logp[i * k..(i + 1) * k];
            let h = self.entropy(i);
            let ge = dent.map_or(0.0, |d| d[i]);
            for j in 0..k {
                let p = row[j].exp();
                let onehot = if j == actions[i] { 1.0 } else { 0.0 };
                // ∂log p_a/∂l_j = 1[j=a] − p_j;  ∂H/∂l_j = −p_j (log p_j + H).
                dlogits[i * k + j] = dlogp[i] * (onehot - p) - ge * p * (row[j] + h);
            }
        }
    }
}
