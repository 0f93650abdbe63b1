//! VariBAD-MAPLE's auxiliary task (Appendix F.6; docs/ALGORITHM.md "VariBAD-MAPLE"): each
//! context extractor's embedding becomes the mean of a Gaussian posterior
//! `q(z_t | h_t) = N(μ_t, diag σ_t²)` with `μ_t = tanh(Linear(h_t))` (the embedding MAPLE
//! already has, which the actor and critics keep reading) and `log σ_t = Linear(h_t)`; a
//! reparameterised sample `z̃_t = μ_t + σ_t ⊙ ε` feeds a decoder that predicts the step's
//! transition `(s_{t+1} − s_t, r_t)` from `(z̃_t, s_t, a_t)`. Per valid entry the loss is
//!
//! `L = w_vae · [ w_s · mean_d (Δŝ_d − Δs_d)² + w_r · (r̂ − r)² + β · KL(q(z_t|h_t) ‖ N(0, I)) ]`,
//!
//! averaged over the batch's valid entries and added to the side's own loss (the critic loss
//! for the value extractor, the actor loss for the policy extractor), so its gradient reaches
//! the embedding, the GRU, the `log σ` head and the decoder. Each extractor has its own head and
//! decoder, in their own parameter arena with their own Adam (same learning rate as the side).

// Entries and dimensions are indexed together in the flat `[N, dim]` layout.
#![allow(clippy::needless_range_loop)]

use maple_core::Rng;
use maple_nn::rows::gather_rows;
use maple_nn::{Activation, Adam, AdamConfig, Init, Mlp, MlpCache, ParamArena};

/// The auxiliary task's settings (VariBAD, Zintgraf et al. 2020, and the official MAPLE code's
/// VariBAD variant where the appendix gives no constant; docs/ALGORITHM.md).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VaeConfig {
    /// Hidden widths (ReLU) of each decoder. Default `[256, 128]`: VariBAD's state decoder
    /// on its MuJoCo tasks (`state_decoder_layers`).
    pub decoder_hidden: Vec<usize>,
    /// Weight `w_s` of the state term. Default 1: VariBAD's `state_loss_coeff`.
    pub state_weight: f32,
    /// Weight `w_r` of the reward term. Default 1: VariBAD's `rew_loss_coeff`.
    pub reward_weight: f32,
    /// Weight `β` of `KL(q(z|h) ‖ N(0, I))`. Default 0.1: the official MAPLE code's VariBAD
    /// variant, whose KL is, like Appendix F.6's, to the fixed prior (VariBAD's own 1.0 weighs a
    /// KL to the previous posterior, a different term).
    pub kl_weight: f32,
    /// Weight `w_vae` of the whole term against the RL loss. Default 1: VariBAD's
    /// `vae_loss_coeff`.
    pub loss_weight: f32,
}

impl Default for VaeConfig {
    fn default() -> Self {
        VaeConfig {
            decoder_hidden: vec![256, 128],
            state_weight: 1.0,
            reward_weight: 1.0,
            kl_weight: 0.1,
            loss_weight: 1.0,
        }
    }
}

impl VaeConfig {
    /// The first field that cannot work, and why.
    pub fn invalid(&self) -> Option<(&'static str, String)> {
        if self.decoder_hidden.is_empty() || self.decoder_hidden.contains(&0) {
            return Some((
                "vae.decoder_hidden",
                format!("{:?}: need at least one positive width", self.decoder_hidden),
            ));
        }
        for (f, v) in [
            ("vae.state_weight", self.state_weight),
            ("vae.reward_weight", self.reward_weight),
            ("vae.kl_weight", self.kl_weight),
            ("vae.loss_weight", self.loss_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Some((f, format!("{v} must be finite and ≥ 0")));
            }
        }
        None
    }
}

/// `KL(N(μ, diag σ²) ‖ N(0, I)) = ½ Σ_k (μ_k² + σ_k² − 1 − 2 log σ_k)` of one entry.
pub fn kl_to_standard_normal(mu: &[f32], log_std: &[f32]) -> f64 {
    mu.iter()
        .zip(log_std)
        .map(|(&m, &l)| {
            let (m, l) = (m as f64, l as f64);
            0.5 * (m * m + (2.0 * l).exp() - 1.0 - 2.0 * l)
        })
        .sum()
}

/// The auxiliary loss of one update, averaged over the valid entries (unweighted terms, so
/// they read on their own scale).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VaeLosses {
    /// `mean_d (Δŝ_d − Δs_d)²`.
    pub state: f32,
    /// `(r̂ − r)²`.
    pub reward: f32,
    /// `KL(q(z|h) ‖ N(0, I))`, in nats.
    pub kl: f32,
    /// The weighted total added to the side's loss.
    pub total: f32,
}

impl VaeLosses {
    /// The term-by-term mean of two sides' losses.
    pub fn mean_with(&self, o: &VaeLosses) -> VaeLosses {
        VaeLosses {
            state: 0.5 * (self.state + o.state),
            reward: 0.5 * (self.reward + o.reward),
            kl: 0.5 * (self.kl + o.kl),
            total: 0.5 * (self.total + o.total),
        }
    }
}

/// What one side's auxiliary term reads: the valid entries' GRU outputs, embeddings and data
/// (each buffer's first `V` rows, `V = vidx.len()`).
pub(crate) struct VaeInputs<'a> {
    /// `[V, Hd]` GRU outputs `h_t`.
    pub h: &'a [f32],
    /// `[V, E]` embeddings `μ_t`.
    pub mu: &'a [f32],
    /// `[V, S]`, `[V, A]`, `[V, S]`, `[V]`: `s_t`, `a_t`, `s_{t+1}`, `r_t`.
    pub obs: &'a [f32],
    pub act: &'a [f32],
    pub next: &'a [f32],
    pub rew: &'a [f32],
    /// The valid entries' indices `r·T + k` into the batch (to gather the noise).
    pub vidx: &'a [usize],
}

/// One extractor's `log σ` head and decoder, their parameters, optimiser and buffers.
pub(crate) struct VaeHead {
    cfg: VaeConfig,
    log_std: Mlp,
    decoder: Mlp,
    pub arena: ParamArena,
    pub opt: Adam,
    ls_cache: MlpCache,
    dec_cache: MlpCache,
    /// `[B·T, E]` standard-normal draws of the batch (gathered to the valid entries).
    pub eps: Vec<f32>,
    eps_c: Vec<f32>,
    dec_in: Vec<f32>,
    d_out: Vec<f32>,
    d_in: Vec<f32>,
    d_ls: Vec<f32>,
    /// `[V, E]` `∂L/∂μ` of the last [`VaeHead::loss_and_backward`] (add it to the embedding's
    /// output gradient).
    pub d_mu: Vec<f32>,
    /// `[V, Hd]` `∂L/∂h` through the `log σ` head (add it to the GRU output gradient).
    pub d_h: Vec<f32>,
    dims: (usize, usize, usize, usize),
}

impl VaeHead {
    /// Builds and initialises (PyTorch's `nn.Linear` default) `log_std.fc0.*` and
    /// `decoder.fc{i}.*` for an extractor of `hd` units, embedding `e`, `s`-dimensional states
    /// and `a`-dimensional actions, with buffers for `n` entries.
    pub fn new(
        cfg: &VaeConfig,
        (s, a, hd, e): (usize, usize, usize, usize),
        n: usize,
        lr: f32,
        rng: &mut Rng,
    ) -> Self {
        let mut arena = ParamArena::new();
        let log_std =
            Mlp::new(&mut arena, "log_std", hd, &[e], Activation::Identity, Activation::Identity);
        let mut sizes = cfg.decoder_hidden.clone();
        sizes.push(s + 1);
        let decoder = Mlp::new(
            &mut arena,
            "decoder",
            e + s + a,
            &sizes,
            Activation::Relu,
            Activation::Identity,
        );
        log_std.init(&mut arena.data, Init::TorchLinear, rng);
        decoder.init(&mut arena.data, Init::TorchLinear, rng);
        let z = |k: usize| vec![0.0f32; k];
        VaeHead {
            cfg: cfg.clone(),
            ls_cache: log_std.cache(n),
            dec_cache: decoder.cache(n),
            opt: Adam::new(AdamConfig::torch_adam(lr), arena.len()),
            log_std,
            decoder,
            arena,
            eps: z(n * e),
            eps_c: z(n * e),
            dec_in: z(n * (e + s + a)),
            d_out: z(n * (s + 1)),
            d_in: z(n * (e + s + a)),
            d_ls: z(n * e),
            d_mu: z(n * e),
            d_h: z(n * hd),
            dims: (s, a, hd, e),
        }
    }

    /// The loss of the valid entries, its gradient into this head's arena (zeroed first), and
    /// `∂L/∂μ`, `∂L/∂h` into [`VaeHead::d_mu`], [`VaeHead::d_h`]. Reads the noise of the
    /// entries from [`VaeHead::eps`].
    pub fn loss_and_backward(&mut self, x: &VaeInputs<'_>) -> VaeLosses {
        let (s, a, hd, e) = self.dims;
        let v = x.vidx.len();
        let w = e + s + a;
        let c = &self.cfg;
        let inv = 1.0 / v as f32;
        gather_rows(&self.eps, x.vidx, e, &mut self.eps_c);
        self.arena.zero_grad();
        let (p, g) = self.arena.split();
        self.log_std.forward(p, &x.h[..v * hd], v, &mut self.ls_cache);
        // log σ, `[V, E]`: the head's output, read from its cache until its backward.
        let ls = self.ls_cache.output();
        // z̃ = μ + σ ε, then the decoder's input [z̃, s, a].
        for i in 0..v {
            let row = &mut self.dec_in[i * w..(i + 1) * w];
            for k in 0..e {
                let j = i * e + k;
                row[k] = x.mu[j] + ls[j].exp() * self.eps_c[j];
            }
            row[e..e + s].copy_from_slice(&x.obs[i * s..(i + 1) * s]);
            row[e + s..].copy_from_slice(&x.act[i * a..(i + 1) * a]);
        }
        let out = self.decoder.forward(p, &self.dec_in[..v * w], v, &mut self.dec_cache);
        let (mut ls_state, mut ls_rew, mut kl) = (0.0f64, 0.0f64, 0.0f64);
        let (ws, wr) = (c.loss_weight * c.state_weight / s as f32, c.loss_weight * c.reward_weight);
        for i in 0..v {
            for d in 0..s {
                let err = out[i * (s + 1) + d] - (x.next[i * s + d] - x.obs[i * s + d]);
                ls_state += (err as f64) * (err as f64);
                self.d_out[i * (s + 1) + d] = 2.0 * ws * err * inv;
            }
            let err = out[i * (s + 1) + s] - x.rew[i];
            ls_rew += (err as f64) * (err as f64);
            self.d_out[i * (s + 1) + s] = 2.0 * wr * err * inv;
            kl += kl_to_standard_normal(&x.mu[i * e..(i + 1) * e], &ls[i * e..(i + 1) * e]);
        }
        self.decoder.backward(
            p,
            g,
            &self.dec_in[..v * w],
            &self.d_out[..v * (s + 1)],
            &mut self.dec_cache,
            Some(&mut self.d_in[..v * w]),
        );
        // Through z̃ = μ + σ ε and β·KL: ∂/∂μ = ∂z̃ + β μ, ∂/∂log σ = ∂z̃ σ ε + β (σ² − 1).
        let beta = c.loss_weight * c.kl_weight * inv;
        for i in 0..v {
            for k in 0..e {
                let j = i * e + k;
                let dz = self.d_in[i * w + k];
                let sigma = ls[j].exp();
                self.d_mu[j] = dz + beta * x.mu[j];
                self.d_ls[j] = dz * sigma * self.eps_c[j] + beta * (sigma * sigma - 1.0);
            }
        }
        self.log_std.backward(
            p,
            g,
            &x.h[..v * hd],
            &self.d_ls[..v * e],
            &mut self.ls_cache,
            Some(&mut self.d_h[..v * hd]),
        );
        let nv = v as f64;
        let (state, reward, kl) = (ls_state / (nv * s as f64), ls_rew / nv, kl / nv);
        let total = c.loss_weight as f64
            * (c.state_weight as f64 * state
                + c.reward_weight as f64 * reward
                + c.kl_weight as f64 * kl);
        VaeLosses { state: state as f32, reward: reward as f32, kl: kl as f32, total: total as f32 }
    }

    /// Adam on this head's parameters with the gradient of the last
    /// [`VaeHead::loss_and_backward`].
    pub fn step(&mut self) {
        let ParamArena { data, grad, .. } = &mut self.arena;
        self.opt.step(data, grad);
    }
}
