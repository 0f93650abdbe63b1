//! VariBAD-MAPLE's auxiliary task (Appendix F.6; docs/ALGORITHM.md "VariBAD-MAPLE"): each
//! context extractor's embedding becomes the mean of a Gaussian posterior
//! `q(z_t | h_t) = N(μ_t, diag σ_t²)` with `μ_t = tanh(Linear(h_t))` (the embedding MAPLE
//! already has) and `log σ_t = Linear(h_t)`; a reparameterised sample `z̃_t = μ_t + σ_t ⊙ ε`
//! feeds a decoder that predicts the step's transition `(s_{t+1} − s_t, r_t)` from
//! `(z̃_t, s_t, a_t)`. Per valid entry the loss is
//!
//! `L = w_vae · [ w_s · E_s + w_r · E_r + β · KL(q(z_t|h_t) ‖ N(0, I)) ]`,
//!
//! with ([`VaeScaling`]) `E_s = Σ_d (Δŝ_d − clip(Δs_d, ±20)/20)²`, `E_r = (r̂ − clip(r, ±20)/20)²`
//! (official MAPLE, the default) or `E_s = mean_d (Δŝ_d − Δs_d)²`, `E_r = (r̂ − r)²` (VariBAD),
//! averaged over the batch's valid entries and added to the side's own loss (the critic loss
//! for the value extractor, the actor loss for the policy extractor), so its gradient reaches
//! the embedding, the GRU, the `log σ` head and the decoder. What the actor and the critics
//! read ([`PolicyInput`]: `z̃`, `μ` or `[μ, log σ²]`) and whether their losses train the
//! extractor too ([`VaeGradient`]) are settings. Each extractor has its own head and decoder,
//! in their own parameter arena with their own Adam (same learning rate as the side).

// Entries and dimensions are indexed together in the flat `[N, dim]` layout.
#![allow(clippy::needless_range_loop)]

use maple_core::Rng;
use maple_nn::onnx::OnnxGraph;
use maple_nn::rows::gather_rows;
use maple_nn::{Activation, Adam, AdamConfig, Init, Mlp, MlpCache, ParamArena};

/// The clip and divisor of [`VaeScaling::Official`]'s targets: `clip(x, ±20) / 20`.
pub const OFFICIAL_TARGET_SCALE: f32 = 20.0;

/// How the reconstruction error is scaled (`vae.scaling`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum VaeScaling {
    /// The official MAPLE code's VariBAD variant (commit `66c9ff6`): the targets `[Δs, r]`
    /// are clipped to `[−20, 20]` and divided by 20, and the squared error is summed over the
    /// `S + 1` dimensions: `w_s·Σ_d (Δŝ_d − clip(Δs_d)/20)² + w_r·(r̂ − clip(r)/20)²`
    /// (official: `w_s = w_r = 1`). The default of [`VaeConfig::default`].
    #[serde(rename = "official")]
    Official,
    /// VariBAD's (Zintgraf et al. 2020): raw targets, the state error averaged over the state
    /// dimensions, `w_s·mean_d (Δŝ_d − Δs_d)² + w_r·(r̂ − r)²` — against `Official` (no clip
    /// active, the same error relative to the target) `400/S` times the state term and 400
    /// times the reward term. What a configuration written before the field reads as.
    #[serde(rename = "varibad")]
    VariBad,
}

/// What the actor and the critics read of each extractor's posterior (`vae.policy_input`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyInput {
    /// The official MAPLE code's: the reparameterised sample `z̃ = μ + σ ⊙ ε` (the one the
    /// decoder decodes), so the KL shapes the input and training sees its noise; the
    /// next-state context of the Bellman target is the next column's sample (a fresh draw at
    /// each row's extra step). Acting with sampled actions (model rollouts) samples `z̃` too;
    /// deterministic acting (evaluation, ONNX export, deployment traces) reads `μ`. The
    /// default of [`VaeConfig::default`].
    Sample,
    /// The mean `μ` only: acting, evaluation and export as MAPLE's; `σ` is seen by the
    /// auxiliary loss alone, so the KL does not shape what the policy reads. What a
    /// configuration written before the field reads as.
    Mean,
    /// VariBAD's: mean and log-variance `[μ, 2 log σ]`, deterministic, twice the context width
    /// the actor and the critics read (the exported policy computes the `log σ` head too; the
    /// read-out `context` stays `μ`).
    MeanLogvar,
}

/// Which losses train the context extractors (`vae.gradient`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VaeGradient {
    /// The official MAPLE code's: each extractor (GRU, embedding, `log σ` head) learns from its
    /// side's RL loss plus the auxiliary loss. The default, also for configurations written
    /// before the field.
    #[default]
    Shared,
    /// VariBAD's (`rlloss_through_encoder = False`): the RL losses' gradient stops at the
    /// context the actor and critics read, so each extractor learns from the auxiliary loss
    /// alone (its Adam moments are already its own: Adam is element-wise; the learning rate
    /// stays the side's).
    VaeOnly,
}

/// [`VaeConfig::scaling`] of a configuration written before the field: today's
/// [`VaeScaling::VariBad`].
fn scaling_before_the_field() -> VaeScaling {
    VaeScaling::VariBad
}

/// [`VaeConfig::policy_input`] of a configuration written before the field:
/// [`PolicyInput::Mean`].
fn policy_input_before_the_field() -> PolicyInput {
    PolicyInput::Mean
}

/// The auxiliary task's settings (VariBAD, Zintgraf et al. 2020, and the official MAPLE code's
/// VariBAD variant where the appendix gives no constant; docs/ALGORITHM.md).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VaeConfig {
    /// Hidden widths (ReLU) of each decoder. Default `[256, 128]`: VariBAD's state decoder
    /// on its MuJoCo tasks (`state_decoder_layers`).
    pub decoder_hidden: Vec<usize>,
    /// Weight `w_s` of the state term. Default 1: VariBAD's `state_loss_coeff`, and the
    /// official code's (unweighted) sum.
    pub state_weight: f32,
    /// Weight `w_r` of the reward term. Default 1: VariBAD's `rew_loss_coeff`, and the
    /// official code's.
    pub reward_weight: f32,
    /// Weight `β` of `KL(q(z|h) ‖ N(0, I))`. Default 0.1: the official MAPLE code's VariBAD
    /// variant, whose KL is, like Appendix F.6's, to the fixed prior (VariBAD's own 1.0 weighs a
    /// KL to the previous posterior, a different term).
    pub kl_weight: f32,
    /// Weight `w_vae` of the whole term against the RL loss. Default 1: VariBAD's
    /// `vae_loss_coeff`, and the official code's.
    pub loss_weight: f32,
    /// How the reconstruction error is scaled. Default [`VaeScaling::Official`]; a
    /// configuration written before the field reads [`VaeScaling::VariBad`] (what it trained
    /// with).
    #[serde(default = "scaling_before_the_field")]
    pub scaling: VaeScaling,
    /// What the actor and the critics read. Default [`PolicyInput::Sample`]; a configuration
    /// written before the field reads [`PolicyInput::Mean`] (what it trained with).
    #[serde(default = "policy_input_before_the_field")]
    pub policy_input: PolicyInput,
    /// Which losses train the extractors. Default (also before the field)
    /// [`VaeGradient::Shared`].
    #[serde(default)]
    pub gradient: VaeGradient,
}

impl Default for VaeConfig {
    fn default() -> Self {
        VaeConfig {
            decoder_hidden: vec![256, 128],
            state_weight: 1.0,
            reward_weight: 1.0,
            kl_weight: 0.1,
            loss_weight: 1.0,
            scaling: VaeScaling::Official,
            policy_input: PolicyInput::Sample,
            gradient: VaeGradient::Shared,
        }
    }
}

impl VaeConfig {
    /// VariBAD's own arrangement (Zintgraf et al. 2020), for Table 2's VariBAD column: raw
    /// targets averaged over the state dimensions ([`VaeScaling::VariBad`]), the policy
    /// reading the belief's mean and log-variance ([`PolicyInput::MeanLogvar`]) and the RL loss
    /// kept out of the encoder ([`VaeGradient::VaeOnly`]); the other fields as
    /// [`VaeConfig::default`] (β = 0.1 to the fixed prior: see its doc line).
    pub fn varibad() -> Self {
        VaeConfig {
            scaling: VaeScaling::VariBad,
            policy_input: PolicyInput::MeanLogvar,
            gradient: VaeGradient::VaeOnly,
            ..VaeConfig::default()
        }
    }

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

    /// How many numbers per embedding unit the actor and the critics read: 2 for
    /// [`PolicyInput::MeanLogvar`], else 1.
    pub fn context_factor(&self) -> usize {
        if self.policy_input == PolicyInput::MeanLogvar { 2 } else { 1 }
    }

    /// Whether the context the actor and the critics read is not the embedding `μ` itself
    /// (it is built from `μ` and the `log σ` head: [`PolicyInput::Sample`],
    /// [`PolicyInput::MeanLogvar`]).
    pub fn reads_posterior(&self) -> bool {
        self.policy_input != PolicyInput::Mean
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
    /// The state term `E_s` in the [`VaeScaling`]'s units (official: summed over the state
    /// dimensions of the `/20` targets; VariBAD: averaged over them, raw).
    pub state: f32,
    /// The reward term `E_r` in the [`VaeScaling`]'s units.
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

/// What [`VaeHead::read_contexts`] reads: the valid entries' GRU outputs and next-step states,
/// their embeddings, and where each row's valid prefix ends.
pub(crate) struct ReadInputs<'a> {
    /// `[V, Hd]` GRU outputs `h_t` and next-step states `h_{t+1}`.
    pub h: &'a [f32],
    pub hn: &'a [f32],
    /// `[V, E]` embeddings `μ(h_t)`, `μ(h_{t+1})`.
    pub mu: &'a [f32],
    pub mun: &'a [f32],
    /// The valid entries' indices `r·T + k`, the batch's columns `T` and valid columns per row.
    pub vidx: &'a [usize],
    pub steps: usize,
    pub lens: &'a [usize],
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
    /// `[B, E]` draws of each row's extra step (the sampled next-state context of a row's
    /// last valid column; [`PolicyInput::Sample`] only).
    pub eps_extra: Vec<f32>,
    eps_c: Vec<f32>,
    /// `[V, E]` `log σ` of the entries [`VaeHead::read_contexts`] is working on.
    ls_next: Vec<f32>,
    dec_in: Vec<f32>,
    d_out: Vec<f32>,
    d_in: Vec<f32>,
    d_ls: Vec<f32>,
    /// `[V, E]` `∂L/∂μ` of the last [`VaeHead::loss_and_backward`], the RL loss's part
    /// included when it was given: the embedding's output gradient.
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
            eps_extra: z(n * e),
            eps_c: z(n * e),
            ls_next: z(n * e),
            dec_in: z(n * (e + s + a)),
            d_out: z(n * (s + 1)),
            d_in: z(n * (e + s + a)),
            d_ls: z(n * e),
            d_mu: z(n * e),
            d_h: z(n * hd),
            dims: (s, a, hd, e),
        }
    }

    /// The contexts the actor and the critics read ([`PolicyInput::Sample`] or
    /// [`PolicyInput::MeanLogvar`]; width `E·`[`VaeConfig::context_factor`]) of the valid
    /// entries now (`z`) and at the next step (`zn`). A sample's noise is the entry's
    /// [`VaeHead::eps`] (the draw [`VaeHead::loss_and_backward`] decodes); the next-step sample
    /// inside a row's valid prefix is the next entry's, at its last valid column the row's
    /// [`VaeHead::eps_extra`].
    pub fn read_contexts(&mut self, x: &ReadInputs<'_>, z: &mut [f32], zn: &mut [f32]) {
        let (_, _, hd, e) = self.dims;
        let v = x.vidx.len();
        let p = &self.arena.data;
        let input = self.cfg.policy_input;
        let ls = self.log_std.forward(p, &x.h[..v * hd], v, &mut self.ls_cache);
        self.ls_next[..v * e].copy_from_slice(ls);
        let ls = &self.ls_next[..v * e];
        for i in 0..v {
            let o = x.vidx[i];
            read_one(
                input,
                &x.mu[i * e..(i + 1) * e],
                &ls[i * e..(i + 1) * e],
                &self.eps[o * e..(o + 1) * e],
                z,
                i,
            );
        }
        let ls = self.log_std.forward(p, &x.hn[..v * hd], v, &mut self.ls_cache);
        self.ls_next[..v * e].copy_from_slice(ls);
        let ls = &self.ls_next[..v * e];
        for i in 0..v {
            let o = x.vidx[i];
            let (r, k) = (o / x.steps, o % x.steps);
            let eps = if k + 1 < x.lens[r] {
                &self.eps[(o + 1) * e..(o + 2) * e]
            } else {
                &self.eps_extra[r * e..(r + 1) * e]
            };
            read_one(input, &x.mun[i * e..(i + 1) * e], &ls[i * e..(i + 1) * e], eps, zn, i);
        }
    }

    /// Whether the RL losses' gradient reaches the extractor through this head
    /// ([`VaeGradient::Shared`]).
    pub fn shared(&self) -> bool {
        self.cfg.gradient == VaeGradient::Shared
    }

    /// A cache for [`VaeHead::log_std_forward`] on up to `rows` rows.
    pub fn log_std_cache(&self, rows: usize) -> MlpCache {
        self.log_std.cache(rows)
    }

    /// `log σ(h)` of `n` rows `h[n, Hd]`, `[n, E]`.
    pub fn log_std_forward<'c>(&self, h: &[f32], n: usize, cache: &'c mut MlpCache) -> &'c [f32] {
        self.log_std.forward(&self.arena.data, h, n, cache)
    }

    /// The `log σ` head on `h` in an ONNX graph (initialisers named from `stem`).
    pub fn onnx_log_std(&self, g: &mut OnnxGraph, h: &str, stem: &str) -> String {
        let e = self.dims.3;
        self.log_std.onnx(g, &self.arena.data, h, stem, 0..e)
    }

    /// The loss of the valid entries, its gradient into this head's arena (zeroed first), and
    /// `∂L/∂μ`, `∂L/∂h` into [`VaeHead::d_mu`], [`VaeHead::d_h`]. Reads the noise of the
    /// entries from [`VaeHead::eps`]. `rl`, when given, is the RL loss's gradient with respect
    /// to the context the actor or the critics read (`[V, E·`[`VaeConfig::context_factor`]`]`):
    /// it is passed on through that context (`μ` for [`PolicyInput::Mean`]; `z̃ = μ + σ ε` for
    /// [`PolicyInput::Sample`]; `[μ, 2 log σ]` for [`PolicyInput::MeanLogvar`]), so that
    /// [`VaeHead::d_mu`] and [`VaeHead::d_h`] then hold the whole gradient at `μ` and
    /// through the `log σ` head.
    pub fn loss_and_backward(&mut self, x: &VaeInputs<'_>, rl: Option<&[f32]>) -> VaeLosses {
        let (s, _, hd, e) = self.dims;
        let v = x.vidx.len();
        gather_rows(&self.eps, x.vidx, e, &mut self.eps_c);
        self.arena.zero_grad();
        // log σ, `[V, E]`: the head's output, read from its cache until its backward.
        self.log_std.forward(&self.arena.data, &x.h[..v * hd], v, &mut self.ls_cache);
        self.decoder_input(x);
        let sums = self.decode_and_backward(x);
        self.posterior_backward(x, rl);
        sums.losses(&self.cfg, v, s)
    }

    /// `z̃ = μ + σ ε` of each entry (`log σ` from the head's cache), then the decoder's input
    /// `[z̃, s, a]`.
    fn decoder_input(&mut self, x: &VaeInputs<'_>) {
        let (s, a, _, e) = self.dims;
        let w = e + s + a;
        let ls = self.ls_cache.output();
        for i in 0..x.vidx.len() {
            let row = &mut self.dec_in[i * w..(i + 1) * w];
            for k in 0..e {
                let j = i * e + k;
                row[k] = x.mu[j] + ls[j].exp() * self.eps_c[j];
            }
            row[e..e + s].copy_from_slice(&x.obs[i * s..(i + 1) * s]);
            row[e + s..].copy_from_slice(&x.act[i * a..(i + 1) * a]);
        }
    }

    /// The decoder on its input, the reconstruction errors and the KL
    /// ([`reconstruction_and_kl`]), and the decoder's backward into its gradient and
    /// `∂L/∂[z̃, s, a]` (`d_in`).
    fn decode_and_backward(&mut self, x: &VaeInputs<'_>) -> LossSums {
        let (s, a, _, e) = self.dims;
        let (v, w) = (x.vidx.len(), e + s + a);
        let (p, g) = self.arena.split();
        let out = self.decoder.forward(p, &self.dec_in[..v * w], v, &mut self.dec_cache);
        let ls = self.ls_cache.output();
        let sums = reconstruction_and_kl(&self.cfg, x, out, ls, self.dims, &mut self.d_out);
        self.decoder.backward(
            p,
            g,
            &self.dec_in[..v * w],
            &self.d_out[..v * (s + 1)],
            &mut self.dec_cache,
            Some(&mut self.d_in[..v * w]),
        );
        sums
    }

    /// Through `z̃ = μ + σ ε` and `β·KL`: `∂/∂μ = ∂z̃ + β μ`, `∂/∂log σ = ∂z̃ σ ε + β (σ² − 1)`,
    /// plus the RL loss's gradient `rl` through the context it read, into `d_mu`, `d_ls`; then
    /// the `log σ` head's backward into its gradient and `d_h`.
    fn posterior_backward(&mut self, x: &VaeInputs<'_>, rl: Option<&[f32]>) {
        let (s, a, hd, e) = self.dims;
        let (v, w) = (x.vidx.len(), e + s + a);
        let c = &self.cfg;
        let beta = c.loss_weight * c.kl_weight * (1.0 / v as f32);
        let (input, f) = (c.policy_input, c.context_factor());
        let ls = self.ls_cache.output();
        for i in 0..v {
            for k in 0..e {
                let j = i * e + k;
                let mut dz = self.d_in[i * w + k];
                let sigma = ls[j].exp();
                if let (Some(rl), PolicyInput::Sample) = (rl, input) {
                    dz += rl[j];
                }
                self.d_mu[j] = dz + beta * x.mu[j];
                self.d_ls[j] = dz * sigma * self.eps_c[j] + beta * (sigma * sigma - 1.0);
                match (rl, input) {
                    (Some(rl), PolicyInput::Mean) => self.d_mu[j] += rl[j],
                    (Some(rl), PolicyInput::MeanLogvar) => {
                        self.d_mu[j] += rl[i * f * e + k];
                        self.d_ls[j] += 2.0 * rl[i * f * e + e + k];
                    }
                    _ => {}
                }
            }
        }
        let (p, g) = self.arena.split();
        self.log_std.backward(
            p,
            g,
            &x.h[..v * hd],
            &self.d_ls[..v * e],
            &mut self.ls_cache,
            Some(&mut self.d_h[..v * hd]),
        );
    }

    /// Adam on this head's parameters with the gradient of the last
    /// [`VaeHead::loss_and_backward`].
    pub fn step(&mut self) {
        let ParamArena { data, grad, .. } = &mut self.arena;
        self.opt.step(data, grad);
    }
}

/// The sums over the valid entries of the squared state and reward errors and of the KL
/// (in `f64`, as accumulated).
struct LossSums {
    state: f64,
    reward: f64,
    kl: f64,
}

impl LossSums {
    /// The means over `v` entries (the state error also over the `s` state dimensions unless
    /// [`VaeScaling::Official`]) and their weighted total.
    fn losses(&self, c: &VaeConfig, v: usize, s: usize) -> VaeLosses {
        let official = c.scaling == VaeScaling::Official;
        let nv = v as f64;
        let state = self.state / (nv * if official { 1.0 } else { s as f64 });
        let (reward, kl) = (self.reward / nv, self.kl / nv);
        let total = c.loss_weight as f64
            * (c.state_weight as f64 * state
                + c.reward_weight as f64 * reward
                + c.kl_weight as f64 * kl);
        VaeLosses { state: state as f32, reward: reward as f32, kl: kl as f32, total: total as f32 }
    }
}

/// The decoder's errors against the [`VaeScaling`]'s targets `[Δs, r]` and the KL of each
/// entry (posterior `x.mu`, `log σ` `ls`), summed, and the weighted loss's gradient at the
/// decoder's output into `d_out[V, S+1]`.
fn reconstruction_and_kl(
    c: &VaeConfig,
    x: &VaeInputs<'_>,
    out: &[f32],
    ls: &[f32],
    (s, _, _, e): (usize, usize, usize, usize),
    d_out: &mut [f32],
) -> LossSums {
    let v = x.vidx.len();
    let inv = 1.0 / v as f32;
    let (mut ls_state, mut ls_rew, mut kl) = (0.0f64, 0.0f64, 0.0f64);
    let official = c.scaling == VaeScaling::Official;
    // The per-dimension weight of the state error: summed (official) or averaged.
    let ws = if official {
        c.loss_weight * c.state_weight
    } else {
        c.loss_weight * c.state_weight / s as f32
    };
    let wr = c.loss_weight * c.reward_weight;
    let target = |t: f32| {
        if official {
            t.clamp(-OFFICIAL_TARGET_SCALE, OFFICIAL_TARGET_SCALE) / OFFICIAL_TARGET_SCALE
        } else {
            t
        }
    };
    for i in 0..v {
        for d in 0..s {
            let err = out[i * (s + 1) + d] - target(x.next[i * s + d] - x.obs[i * s + d]);
            ls_state += (err as f64) * (err as f64);
            d_out[i * (s + 1) + d] = 2.0 * ws * err * inv;
        }
        let err = out[i * (s + 1) + s] - target(x.rew[i]);
        ls_rew += (err as f64) * (err as f64);
        d_out[i * (s + 1) + s] = 2.0 * wr * err * inv;
        kl += kl_to_standard_normal(&x.mu[i * e..(i + 1) * e], &ls[i * e..(i + 1) * e]);
    }
    LossSums { state: ls_state, reward: ls_rew, kl }
}

/// Entry `i` of the context the policy reads: `z̃ = μ + σ ε` ([`PolicyInput::Sample`]) or
/// `[μ, 2 log σ]` ([`PolicyInput::MeanLogvar`]) into `out[i·E·f ..]`.
pub(crate) fn read_one(
    input: PolicyInput,
    mu: &[f32],
    ls: &[f32],
    eps: &[f32],
    out: &mut [f32],
    i: usize,
) {
    let e = mu.len();
    match input {
        PolicyInput::Sample => {
            for k in 0..e {
                out[i * e + k] = mu[k] + ls[k].exp() * eps[k];
            }
        }
        PolicyInput::MeanLogvar => {
            let row = &mut out[i * 2 * e..(i + 1) * 2 * e];
            row[..e].copy_from_slice(mu);
            for k in 0..e {
                row[e + k] = 2.0 * ls[k];
            }
        }
        PolicyInput::Mean => out[i * e..(i + 1) * e].copy_from_slice(mu),
    }
}
