//! MAPLE's context-aware SAC (Chen et al. 2021, Appendix D; docs/REFERENCES.md R2.4,
//! R2.5, R2.7): two recurrent context extractors over `(s_t, a_{t−1})`, a tanh-Gaussian actor
//! and twin critics that read `[z_t, s_t(, a_t)]`, trained on `H`-step windows
//! ([`maple_data::SequenceBatch`]) replayed from their stored start hidden states.
//!
//! **Networks.** Policy extractor `GRU(S+A → 128)` + embedding `z^π = tanh(Linear(128 → 16))`;
//! value extractor likewise, shared by Q1 and Q2 (the official code; polixir gives each critic its
//! own embedding). Skip connection: actor input `[z^π_t, s_t]`, critic input `[z^v_t, s_t, a_t]`.
//! Actor `[256, 256]` ReLU → `(μ, log σ)` (official clips: `log σ ∈ [−5, 2]`, `μ ∈ [−9, 9]`);
//! critics `[256, 256]` ReLU → 1. Initialisation: PyTorch defaults (polixir) — GRU
//! `U(±1/√H)`, linears `nn.Linear`'s; the official TF code uses Glorot-uniform.
//!
//! **Targets.** Polyak copies (τ = 0.005, every step) of the two critic MLPs only. Like both
//! references there is no target GRU or target embedding: the bootstrap embedding `z^v_{t+1}`
//! comes from the *online* value extractor (stop-gradient). The target arena is a full copy of
//! the value arena whose extractor part is never read.
//!
//! **One update** ([`ContextSac::update`]), in polixir's order (critic → α → actor):
//! 1. re-run both GRUs from the stored start states over the `H` columns with the valid mask
//!    (truncated BPTT; masked steps carry the state); the next-step states are the outputs
//!    shifted left by one, and for each row's last valid column one extra GRU step on
//!    `(s_{t+1}, a_t)` from the final state;
//! 2. `y = r + γ(1−d)(min_j Q̄_j(z^v_{t+1}, s_{t+1}, a′) − α log π(a′|z^π_{t+1}, s_{t+1}))`,
//!    `a′ ~ π`, clipped to `q_target_bounds` when set, stop-gradient;
//! 3. critic loss `½(L1 + L2)`, `L_j = Σ_valid (Q_j − y)² / N_valid`, one Adam over value GRU +
//!    embedding + both critics (per-head gradient = the official `0.5·Σ(y − Q_j)²/N`);
//! 4. `L_α = −log α · Σ_valid (log π(ã|z^π, s) + H̄) / N_valid`, Adam on `log α`;
//! 5. actor loss `Σ_valid (α log π(ã|z^π, s) − min_j Q_j(z^v, s, ã)) / N_valid` with the new α,
//!    the just-updated critics, and `z^v` from step 1 detached (polixir); gradients flow through
//!    the policy embedding and GRU unless `freeze_policy_extractor` (the official code's bug);
//! 6. Polyak averaging of the target critics.
//!
//! Steps 4 and 5 swap with [`ContextSacConfig::update_order`] =
//! [`UpdateOrder::CriticActorAlpha`] (the actor then uses the α of the target, like
//! [`crate::sac::Sac`]'s default); [`ContextSacConfig::context`] = false drops the contexts
//! from the actor's and critics' inputs (plain SAC on the valid entries). The formulas shared
//! with [`crate::sac::Sac`] live in [`crate::sac_core`].
//!
//! Every buffer is allocated at construction for `batch_rows × horizon` entries; an update
//! allocates nothing.
//!
//! **Work.** Only the GRUs run over every `(row, column)` of the window; everything after them
//! (embeddings, target, critics, actor, their backward passes) runs on the valid entries only,
//! gathered into dense buffers (padding contributes exactly zero to every loss and gradient, so
//! this removes work, not terms). The two extractors' forward passes run in parallel, and so do
//! the twin critics (target, critic loss, actor loss), each critic training on its own slice
//! of the value arena; `gemm` splits the remaining large products by output. Results do not
//! depend on the thread count.
//!
//! ```
//! use maple_agents::context_sac::{ContextSac, ContextSacConfig};
//! use maple_core::Rng;
//! use maple_data::{PoolDims, SequenceBatch};
//!
//! let mut cfg = ContextSacConfig::new(3, 2);
//! (cfg.rnn_hidden, cfg.embed_dim, cfg.batch_rows, cfg.horizon) = (8, 4, 4, 3);
//! cfg.actor_hidden = vec![16, 16];
//! cfg.critic_hidden = vec![16, 16];
//! let mut rng = Rng::new(0);
//! let mut agent = ContextSac::new(cfg, &mut rng).unwrap();
//! let mut batch = SequenceBatch::new(PoolDims { obs_dim: 3, act_dim: 2, horizon: 3, hidden: 8 }, 4);
//! batch.valid.fill(1.0);
//! let m = agent.update(&batch, &mut rng).unwrap();
//! assert!(m.qf1_loss.is_finite());
//! // s_t, a_{t−1}, r_{t−1} (read only with `reward_input`), h_{t−1}.
//! let (action, hidden) = agent.act(&[0.1; 3], &[0.0; 2], &[0.0], &[0.0; 8], 1, true, &mut rng);
//! assert_eq!((action.len(), hidden.len()), (2, 8));
//! ```

// Entries, critics and action dimensions are indexed together in the flat `[N, dim]` layout.
#![allow(clippy::needless_range_loop)]

use std::path::Path;

use maple_core::Rng;
use maple_core::tensor_file::{TensorFile, TensorFileError, TensorFileWriter};
use maple_data::{EXTRACTOR_INPUT_EXTRA, Extractor, SequenceBatch, SequenceEncoder};
use maple_nn::onnx::OnnxGraph;
use maple_nn::rows::{gather_rows, scatter_rows, split_halves};
use maple_nn::{
    Activation, Adam, AdamConfig, Checkpoint, GaussianCache, GaussianHeadConfig, Gru, GruCache,
    Init, Mlp, MlpCache, ParamArena, TanhGaussian,
};

use crate::sac_core::{self, UpdateOrder};

pub mod vae;
pub use vae::{PolicyInput, VaeGradient, VaeScaling};
use vae::{ReadInputs, VaeHead, VaeInputs};
pub use vae::{VaeConfig, VaeLosses};

/// What can go wrong building, updating, saving or loading a [`ContextSac`].
#[derive(Debug, thiserror::Error)]
pub enum ContextSacError {
    /// A configuration field cannot work.
    #[error("invalid context SAC config: {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Why, and what a valid value is.
        reason: String,
    },
    /// A batch does not fit the agent.
    #[error("bad sequence batch: {what}: {reason}")]
    Batch {
        /// Which part.
        what: &'static str,
        /// What was expected versus found.
        reason: String,
    },
    /// Reading or writing a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] maple_nn::NnError),
    /// Reading or writing a training-state file ([`ContextSac::save_state`]) failed, or the file
    /// is damaged, of another kind, or does not fit.
    #[error("context SAC training state: {0}")]
    State(#[from] TensorFileError),
}

/// The [`maple_core::tensor_file::KIND_KEY`] of [`ContextSac::save_state`] files.
pub const STATE_KIND: &str = "context_sac_state";

/// The context-aware SAC's hyper-parameters (defaults: the paper and the official code, docs/REFERENCES.md R2.9).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContextSacConfig {
    /// Observation dimension `S`.
    pub obs_dim: usize,
    /// Action dimension `A` (actions in `[−1, 1]^A`).
    pub act_dim: usize,
    /// GRU units of each context extractor. Reference: 128.
    pub rnn_hidden: usize,
    /// Width of the tanh embedding `z`. Reference: 16.
    pub embed_dim: usize,
    /// Actor hidden widths (ReLU). Reference: `[256, 256]`.
    pub actor_hidden: Vec<usize>,
    /// Hidden widths of each critic (ReLU). Reference: `[256, 256]`.
    pub critic_hidden: Vec<usize>,
    /// Discount γ. Reference: 0.99.
    pub gamma: f32,
    /// Polyak coefficient τ of the target critics, every step. Reference: 0.005.
    pub tau: f32,
    /// Adam learning rate of the policy side (GRU + embedding + actor). Reference: 3e-4.
    pub actor_lr: f32,
    /// Adam learning rate of the value side (GRU + embedding + both critics). Reference: 3e-4.
    pub critic_lr: f32,
    /// Adam learning rate on `log α`. Reference: 3e-4.
    pub alpha_lr: f32,
    /// Initial temperature α. Reference: 1.
    pub init_alpha: f32,
    /// Tune α automatically (reference: yes).
    pub auto_alpha: bool,
    /// Target entropy H̄. Official MAPLE: −3 for every task; polixir: −A.
    pub target_entropy: f32,
    /// The actor head: official `log σ ∈ [−5, 2]`, `μ ∈ [−9, 9]` (polixir: `[−20, 2]`, none).
    pub head: GaussianHeadConfig,
    /// Clip of the Bellman target `y` to `[lo, hi]`: the data-derived bounds of docs/REFERENCES.md R2.7 (see
    /// [`q_target_bounds`]); `None` = no clip.
    pub q_target_bounds: Option<(f32, f32)>,
    /// Keep the policy GRU and embedding at their initial values (ablation reproducing the
    /// official code, whose actor variable list matches no extractor variable). Default false.
    pub freeze_policy_extractor: bool,
    /// Most rows of one batch (buffers are preallocated for it). Reference: 256.
    pub batch_rows: usize,
    /// Most columns `H` of one batch. Reference: 10 (MAPLE-200: 20).
    pub horizon: usize,
    /// Whether the temperature or the actor is updated first after the critics. Default (also
    /// for configs written before the field existed): [`UpdateOrder::CriticAlphaActor`]
    /// (polixir).
    #[serde(default = "UpdateOrder::context_sac_default")]
    pub update_order: UpdateOrder,
    /// Feed the contexts `z^π`, `z^v` to the actor and the critics (MAPLE; the default, also for
    /// configs written before the field existed). `false` switches the context extractors off:
    /// the actor reads `s_t`, the critics `(s_t, a_t)`, the GRUs and embeddings are neither run
    /// nor trained in updates (they stay in the arenas, so the layout and the files keep their
    /// tensors, and acting still advances the hidden state) — a plain SAC on the windows'
    /// valid entries, for the comparison with [`crate::sac::Sac`] and as an ablation.
    #[serde(default = "context_default")]
    pub context: bool,
    /// VariBAD-MAPLE's auxiliary task ([`vae`]): a Gaussian posterior over each extractor's
    /// context, a decoder of the step's transition, and the reconstruction + KL loss added to
    /// that extractor's side. `None` (MAPLE; the default, also for configs written before the
    /// field existed) builds none of it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vae: Option<VaeConfig>,
    /// Both extractors also read the previous reward: their input is `(s_t, a_{t−1}, r_{t−1})`
    /// (VariBAD's encoder) instead of MAPLE's `(s_t, a_{t−1})`. `r_{t−1}` is the stored reward of
    /// the previous step — in model windows the penalised, clipped `r̃`, which equals the
    /// model's reward for `varibad` (λ = 0, no clip) — and zero at a trajectory's or episode's
    /// start. Default false (MAPLE; also for configs written before the field existed).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub reward_input: bool,
}

/// [`ContextSacConfig::context`]'s default: on.
fn context_default() -> bool {
    true
}

impl ContextSacConfig {
    /// The reference defaults for `obs_dim`-dimensional observations and `act_dim` actions.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        ContextSacConfig {
            obs_dim,
            act_dim,
            rnn_hidden: 128,
            embed_dim: 16,
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            gamma: 0.99,
            tau: 0.005,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            alpha_lr: 3e-4,
            init_alpha: 1.0,
            auto_alpha: true,
            target_entropy: -3.0,
            head: GaussianHeadConfig { log_std_min: -5.0, log_std_max: 2.0, mean_clip: Some(9.0) },
            q_target_bounds: None,
            freeze_policy_extractor: false,
            batch_rows: 256,
            horizon: 10,
            update_order: UpdateOrder::context_sac_default(),
            context: true,
            vae: None,
            reward_input: false,
        }
    }

    /// The extractors' input width: `S + A`, plus 1 with [`ContextSacConfig::reward_input`].
    pub fn extractor_in(&self) -> usize {
        self.obs_dim + self.act_dim + usize::from(self.reward_input)
    }

    /// The width of the context the actor and critics read: `embed_dim` (twice that with
    /// [`PolicyInput::MeanLogvar`]), or 0 with [`ContextSacConfig::context`] off.
    pub fn context_width(&self) -> usize {
        if self.context { self.embed_dim * self.context_factor() } else { 0 }
    }

    /// Numbers per embedding unit the actor and the critics read ([`VaeConfig::context_factor`];
    /// 1 without the auxiliary task).
    fn context_factor(&self) -> usize {
        self.vae.as_ref().map_or(1, VaeConfig::context_factor)
    }

    /// Whether the actor and the critics read a context built from the posterior rather than
    /// the embedding itself ([`VaeConfig::reads_posterior`]).
    fn reads_posterior(&self) -> bool {
        self.vae.as_ref().is_some_and(VaeConfig::reads_posterior)
    }

    /// Checks every field; the message says what to change.
    pub fn validate(&self) -> Result<(), ContextSacError> {
        let bad =
            |field: &'static str, reason: String| Err(ContextSacError::Config { field, reason });
        for (f, v) in [
            ("obs_dim", self.obs_dim),
            ("act_dim", self.act_dim),
            ("rnn_hidden", self.rnn_hidden),
            ("embed_dim", self.embed_dim),
            ("batch_rows", self.batch_rows),
            ("horizon", self.horizon),
        ] {
            if v == 0 {
                return bad(f, "must be positive".into());
            }
        }
        for (f, h) in [("actor_hidden", &self.actor_hidden), ("critic_hidden", &self.critic_hidden)]
        {
            if h.is_empty() || h.contains(&0) {
                return bad(f, format!("{h:?}: need at least one positive width"));
            }
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return bad("gamma", format!("{} is outside [0, 1)", self.gamma));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", format!("{} is outside (0, 1]", self.tau));
        }
        for (f, v) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("alpha_lr", self.alpha_lr),
            ("init_alpha", self.init_alpha),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, format!("{v} must be positive and finite"));
            }
        }
        if !self.target_entropy.is_finite() {
            return bad("target_entropy", "must be finite".into());
        }
        if self.head.log_std_min.partial_cmp(&self.head.log_std_max)
            != Some(std::cmp::Ordering::Less)
        {
            return bad("head.log_std_min", "must be below head.log_std_max".into());
        }
        if let Some(c) = self.head.mean_clip
            && c.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        {
            return bad("head.mean_clip", format!("{c} must be positive"));
        }
        if let Some((lo, hi)) = self.q_target_bounds
            && lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less)
        {
            return bad("q_target_bounds", format!("({lo}, {hi}): need lo < hi"));
        }
        if let Some(v) = &self.vae {
            if !self.context {
                return bad("vae", "the auxiliary task needs the contexts (context = true)".into());
            }
            if let Some((field, reason)) = v.invalid() {
                return bad(field, reason);
            }
        }
        Ok(())
    }
}

/// The Bellman-target clip of docs/REFERENCES.md R2.7: `[r_min′/(1−γ), r_max/(1−γ)]` with
/// `r_min′ = r_min − penalty_clip·λ·lower_scale` (the same lower bound as the model-reward clip;
/// `lower_scale` = 1.2 for the official halfcheetah-medium-expert, else 1).
pub fn q_target_bounds(
    r_min: f32,
    r_max: f32,
    penalty_clip: f32,
    lambda: f32,
    lower_scale: f32,
    gamma: f32,
) -> (f32, f32) {
    let lo = r_min - penalty_clip * lambda * lower_scale;
    (lo / (1.0 - gamma), r_max / (1.0 - gamma))
}

/// What one update measured (CleanRL-style names in the comments).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContextSacMetrics {
    /// `losses/qf1_loss`: `Σ_valid (Q1 − y)² / N_valid`.
    pub qf1_loss: f32,
    /// `losses/qf2_loss`.
    pub qf2_loss: f32,
    /// `losses/qf1_values`: masked mean of `Q1(z^v, s, a)`.
    pub q1_mean: f32,
    /// Masked mean of the (clipped) target `y`.
    pub target_q_mean: f32,
    /// Share of the valid entries whose target was raised to the lower bound of
    /// `q_target_bounds` (0 without bounds).
    pub target_clipped_low: f32,
    /// Share whose target was lowered to the upper bound.
    pub target_clipped_high: f32,
    /// `losses/actor_loss`.
    pub actor_loss: f32,
    /// `losses/alpha` after the update.
    pub alpha: f32,
    /// `losses/alpha_loss`.
    pub alpha_loss: f32,
    /// Masked mean of `−log π(ã|z^π, s)`.
    pub entropy: f32,
    /// Valid `(row, t)` entries in the batch.
    pub valid: usize,
    /// VariBAD-MAPLE's auxiliary losses, the mean of the two extractors' (`None` without
    /// [`ContextSacConfig::vae`]).
    pub vae: Option<VaeLosses>,
}

/// Wall seconds of the parts of the updates since [`ContextSac::set_profiling`] switched the
/// clock on (`maple bench`'s roofline of the update). Each part is timed around the calls that
/// do it, whatever runs inside in parallel.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct UpdateProfile {
    /// Updates timed.
    pub updates: u64,
    /// Step 1: both GRUs over the windows and the extra step, and the embeddings.
    pub gru_forward: f64,
    /// The actor at the current inputs, its sample for the temperature and actor steps, and
    /// the temperature step.
    pub actor_forward: f64,
    /// Step 2: the next-state actor and both target critics, the Bellman target.
    pub target: f64,
    /// Step 3's critics: forward, loss, backward of both.
    pub critics: f64,
    /// Step 3's value embedding and value GRU backward.
    pub value_extractor_backward: f64,
    /// Step 5 without the extractor: both critics on the actor's actions, their input
    /// gradients, the head, the actor's backward.
    pub actor_backward: f64,
    /// Step 5's policy embedding and policy GRU backward.
    pub policy_extractor_backward: f64,
    /// VariBAD's auxiliary heads and decoders (forward, loss, backward), both sides.
    pub vae: f64,
    /// The Adam steps and the Polyak averaging.
    pub optimisers: f64,
}

/// The clock of [`UpdateProfile`]: `Some(now)` only while profiling.
fn tick(on: bool) -> Option<std::time::Instant> {
    on.then(std::time::Instant::now)
}

/// Adds the seconds since `t` to `slot` (nothing when not profiling).
fn tock(slot: &mut f64, t: Option<std::time::Instant>) {
    if let Some(t) = t {
        *slot += t.elapsed().as_secs_f64();
    }
}

/// Preallocated buffers of one update, `N = batch_rows · horizon` entries.
struct Scratch {
    /// `[N, S+A]` GRU inputs `concat(s_t, a_{t−1})`.
    x: Vec<f32>,
    /// `[B, S+A]` inputs of the extra step `(s_{t+1}, a_t)` at each row's last valid column.
    x_extra: Vec<f32>,
    /// `[B]` valid columns per row.
    lens: Vec<usize>,
    /// `[N, Hd]` GRU outputs, policy and value.
    y_p: Vec<f32>,
    y_v: Vec<f32>,
    /// `[B, Hd]` extra-step state, policy and value.
    h_extra: Vec<f32>,
    h_extra_v: Vec<f32>,
    /// `[V]` the valid entries `r·T + k` in row-major order (`V = n_valid`): everything after
    /// the GRUs runs on these entries only (padding contributes exactly zero).
    vidx: Vec<usize>,
    /// `[V, Hd]` GRU outputs and next-step states of the valid entries.
    yc_p: Vec<f32>,
    yc_v: Vec<f32>,
    hnc_p: Vec<f32>,
    hnc_v: Vec<f32>,
    /// `[V, ·]` the batch's valid entries: `s`, `a`, `s′`, `r`, `d`, and the two noises.
    obs_c: Vec<f32>,
    act_c: Vec<f32>,
    next_c: Vec<f32>,
    rew_c: Vec<f32>,
    term_c: Vec<f32>,
    eps_next_c: Vec<f32>,
    eps_pi_c: Vec<f32>,
    /// `[V, Hd]` embedding-input gradient of the valid entries (scattered into `dh`).
    dh_c: Vec<f32>,
    /// `[V, A]` actor outputs at the next-state inputs.
    mean_n: Vec<f32>,
    log_std_n: Vec<f32>,
    /// Valid entries whose next-state actor input is not the next entry's current one, and
    /// their inputs `[·, E + S]`.
    extra: Vec<usize>,
    actor_in_x: Vec<f32>,
    /// `[V, E·f]` the contexts the actor and the critics read, now / next: the embeddings
    /// (MAPLE; [`PolicyInput::Mean`]), or built from the posterior ([`Scratch::post`]).
    zp: Vec<f32>,
    zv: Vec<f32>,
    zpn: Vec<f32>,
    zvn: Vec<f32>,
    /// Whether the contexts are built from the posterior ([`VaeConfig::reads_posterior`]);
    /// then the embeddings `μ` now / next, `[V, E]`, are these (else empty).
    post: bool,
    mu_p: Vec<f32>,
    mu_v: Vec<f32>,
    mun_p: Vec<f32>,
    mun_v: Vec<f32>,
    actor_in: Vec<f32>,
    critic_in: Vec<f32>,
    mean: Vec<f32>,
    log_std: Vec<f32>,
    eps_next: Vec<f32>,
    eps_pi: Vec<f32>,
    a_next: Vec<f32>,
    logp_next: Vec<f32>,
    a_pi: Vec<f32>,
    logp: Vec<f32>,
    y: Vec<f32>,
    q: [Vec<f32>; 2],
    dq: [Vec<f32>; 2],
    dcin: [Vec<f32>; 2],
    dz: Vec<f32>,
    dh: Vec<f32>,
    dmean: Vec<f32>,
    dlog_std: Vec<f32>,
    dout: Vec<f32>,
    dain: Vec<f32>,
    da: Vec<f32>,
    dlogp: Vec<f32>,
    mask: Vec<f32>,
    n_valid: usize,
}

impl Scratch {
    /// What `which` extractor's auxiliary task reads: its GRU outputs and embeddings of the
    /// valid entries, and their data (needs [`ContextSac::forward_extractors`]).
    fn vae_inputs(&self, which: Extractor) -> VaeInputs<'_> {
        let (h, mu) = match (which, self.post) {
            (Extractor::Policy, false) => (&self.yc_p, &self.zp),
            (Extractor::Value, false) => (&self.yc_v, &self.zv),
            (Extractor::Policy, true) => (&self.yc_p, &self.mu_p),
            (Extractor::Value, true) => (&self.yc_v, &self.mu_v),
        };
        VaeInputs {
            h,
            mu,
            obs: &self.obs_c,
            act: &self.act_c,
            next: &self.next_c,
            rew: &self.rew_c,
            vidx: &self.vidx,
        }
    }

    fn new(c: &ContextSacConfig) -> Self {
        let (b, s, a, hd, e) = (c.batch_rows, c.obs_dim, c.act_dim, c.rnn_hidden, c.embed_dim);
        let n = b * c.horizon;
        let z = |k: usize| vec![0.0f32; k];
        // The width of the contexts the actor and the critics read (with the contexts on).
        let ew = e * c.context_factor();
        let post = c.reads_posterior();
        let np = if post { n * e } else { 0 };
        Scratch {
            x: z(n * c.extractor_in()),
            x_extra: z(b * c.extractor_in()),
            lens: vec![0; b],
            y_p: z(n * hd),
            y_v: z(n * hd),
            h_extra: z(b * hd),
            h_extra_v: z(b * hd),
            vidx: Vec::with_capacity(n),
            yc_p: z(n * hd),
            yc_v: z(n * hd),
            hnc_p: z(n * hd),
            hnc_v: z(n * hd),
            obs_c: z(n * s),
            act_c: z(n * a),
            next_c: z(n * s),
            rew_c: z(n),
            term_c: z(n),
            eps_next_c: z(n * a),
            eps_pi_c: z(n * a),
            dh_c: z(n * hd),
            mean_n: z(n * a),
            log_std_n: z(n * a),
            extra: Vec::with_capacity(n),
            actor_in_x: z(n * (ew + s)),
            zp: z(n * ew),
            zv: z(n * ew),
            zpn: z(n * ew),
            zvn: z(n * ew),
            post,
            mu_p: z(np),
            mu_v: z(np),
            mun_p: z(np),
            mun_v: z(np),
            actor_in: z(n * (ew + s)),
            critic_in: z(n * (ew + s + a)),
            mean: z(n * a),
            log_std: z(n * a),
            eps_next: z(n * a),
            eps_pi: z(n * a),
            a_next: z(n * a),
            logp_next: z(n),
            a_pi: z(n * a),
            logp: z(n),
            y: z(n),
            q: [z(n), z(n)],
            dq: [z(n), z(n)],
            dcin: [z(n * (ew + s + a)), z(n * (ew + s + a))],
            dz: z(n * ew),
            dh: z(n * hd),
            dmean: z(n * a),
            dlog_std: z(n * a),
            dout: z(n * 2 * a),
            dain: z(n * (ew + s)),
            da: z(n * a),
            dlogp: z(n),
            mask: z(n),
            n_valid: 0,
        }
    }
}

/// Layer definitions (where the parameters live) of both sides.
#[derive(Clone, Debug)]
struct Nets {
    p_gru: Gru,
    p_emb: Mlp,
    actor: Mlp,
    v_gru: Gru,
    v_emb: Mlp,
    q: [Mlp; 2],
    /// The critics with slots relative to their own parameter range `q_range[j]` (so the two
    /// can be trained in parallel on disjoint slices of the value arena).
    q_local: [Mlp; 2],
    q_range: [std::ops::Range<usize>; 2],
    /// First parameter of the actor MLP in the policy arena (the extractor lies before it).
    actor_start: usize,
    /// First parameter of the critics in the value arena (both critics lie after it).
    critic_start: usize,
}

struct Caches {
    p_gru: GruCache,
    v_gru: GruCache,
    step: GruCache,
    step_v: GruCache,
    p_emb: MlpCache,
    v_emb: MlpCache,
    emb_next: MlpCache,
    emb_next_v: MlpCache,
    actor: MlpCache,
    actor_next: MlpCache,
    q: [MlpCache; 2],
    head: GaussianCache,
}

/// Rows one acting task computes at a time, so that a block's buffers stay small (the GRU step
/// touches about 1.6 MB for 256 rows at MAPLE's sizes, by its buffer sizes; 128, 512 and 1,024
/// rows measured no faster). Blocks start at multiples of this count whatever the thread
/// count, so the results do not depend on it.
pub const ACT_BLOCK_ROWS: usize = 256;

/// Acting buffers for up to `capacity` rows ([`ContextSac::act_scratch`]): the draws and
/// log-probabilities of all rows, and one block's buffers per acting task.
pub struct ContextActScratch {
    capacity: usize,
    eps: Vec<f32>,
    /// `[capacity, embed_dim]` draws of the sampled contexts ([`PolicyInput::Sample`] with
    /// sampled actions; empty otherwise).
    eps_z: Vec<f32>,
    logp: Vec<f32>,
    /// `[capacity, embed_dim]`: the context `z = φ^π(h_t)` each row acted on (VariBAD-MAPLE:
    /// the posterior mean `μ` its input was built from).
    z: Vec<f32>,
    blocks: Vec<ActBlock>,
}

/// The inputs and outputs of some rows of one [`ContextSac::act_into`] call.
struct ActRows<'a> {
    obs: &'a [f32],
    last_action: &'a [f32],
    last_reward: &'a [f32],
    hidden: &'a [f32],
    /// The normal draws (`None`: deterministic actions).
    eps: Option<&'a [f32]>,
    /// The draws of the sampled contexts `z̃ = μ + σ ε` (`None`: the policy reads `μ` or
    /// `[μ, log σ²]`).
    eps_z: Option<&'a [f32]>,
    action: &'a mut [f32],
    new_hidden: &'a mut [f32],
    logp: &'a mut [f32],
    /// `[rows, embed_dim]` contexts out.
    z: &'a mut [f32],
}

impl<'a> ActRows<'a> {
    /// The first `k` rows and the rest.
    fn split_at(self, k: usize, s: usize, a: usize, hd: usize) -> (ActRows<'a>, ActRows<'a>) {
        let e = self.z.len() / self.logp.len().max(1);
        let (o0, o1) = self.obs.split_at(k * s);
        let (l0, l1) = self.last_action.split_at(k * a);
        let (r0, r1) = self.last_reward.split_at(k);
        let (h0, h1) = self.hidden.split_at(k * hd);
        let (e0, e1) = match self.eps {
            Some(e) => {
                let (x, y) = e.split_at(k * a);
                (Some(x), Some(y))
            }
            None => (None, None),
        };
        let (ez0, ez1) = match self.eps_z {
            Some(z) => {
                let (x, y) = z.split_at(k * e);
                (Some(x), Some(y))
            }
            None => (None, None),
        };
        let (a0, a1) = self.action.split_at_mut(k * a);
        let (n0, n1) = self.new_hidden.split_at_mut(k * hd);
        let (p0, p1) = self.logp.split_at_mut(k);
        let (z0, z1) = self.z.split_at_mut(k * e);
        (
            ActRows {
                obs: o0,
                last_action: l0,
                last_reward: r0,
                hidden: h0,
                eps: e0,
                eps_z: ez0,
                action: a0,
                new_hidden: n0,
                logp: p0,
                z: z0,
            },
            ActRows {
                obs: o1,
                last_action: l1,
                last_reward: r1,
                hidden: h1,
                eps: e1,
                eps_z: ez1,
                action: a1,
                new_hidden: n1,
                logp: p1,
                z: z1,
            },
        )
    }
}

/// One task's buffers for [`ACT_BLOCK_ROWS`] rows.
struct ActBlock {
    x: Vec<f32>,
    actor_in: Vec<f32>,
    /// The policy side's `log σ` head and the context built from it (the auxiliary task with
    /// a context read from the posterior; else unused).
    ls: Option<MlpCache>,
    ctx: Vec<f32>,
    mean: Vec<f32>,
    log_std: Vec<f32>,
    gru: GruCache,
    emb: MlpCache,
    actor: MlpCache,
    head: GaussianCache,
}

impl ContextActScratch {
    /// `log π(a|·)` per row, `[capacity]`: the first `n` entries are the last
    /// [`ContextSac::act_into`]'s rows.
    pub fn log_probs(&self) -> &[f32] {
        &self.logp
    }

    /// The contexts `z = φ^π(h_t)` (the policy extractor's embedding of the new hidden state)
    /// the last [`ContextSac::act_into`]'s rows acted on, `[capacity, embed_dim]`: the first
    /// `n` rows are that call's (the read-out of Appendix F.5). With the auxiliary task this
    /// is the posterior mean `μ` under every [`PolicyInput`] (the actor read `μ`, a sample
    /// `μ + σ ε`, or `[μ, log σ²]` built from it).
    pub fn contexts(&self) -> &[f32] {
        &self.z
    }
}

impl std::fmt::Debug for ContextActScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ContextActScratch")
            .field("capacity", &self.capacity)
            .finish_non_exhaustive()
    }
}

/// The MAPLE agent: both extractors, actor, twin critics, targets, temperature, optimisers.
pub struct ContextSac {
    cfg: ContextSacConfig,
    nets: Nets,
    /// Policy GRU + embedding + actor.
    policy: ParamArena,
    /// Value GRU + embedding + Q1 + Q2.
    value: ParamArena,
    /// Copy of `value`; only its critic part is read (and Polyak-averaged).
    target: ParamArena,
    head: TanhGaussian,
    log_alpha: f32,
    /// The policy side's Adam, stored as two element-wise-identical halves (extractor, actor) so
    /// the frozen-extractor ablation can skip the first.
    extractor_opt: Adam,
    actor_opt: Adam,
    value_opt: Adam,
    alpha_opt: Adam,
    updates: u64,
    caches: Caches,
    sc: Scratch,
    /// VariBAD-MAPLE's heads and decoders, when [`ContextSacConfig::vae`] is set.
    vae: Option<Vaes>,
    /// Whether updates time their parts, and the times so far.
    profiling: bool,
    profile: UpdateProfile,
}

/// Both extractors' auxiliary heads and their last losses.
struct Vaes {
    policy: VaeHead,
    value: VaeHead,
    last_policy: VaeLosses,
    last_value: VaeLosses,
}

impl std::fmt::Debug for ContextSac {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ContextSac")
            .field("cfg", &self.cfg)
            .field("alpha", &self.alpha())
            .field("updates", &self.updates)
            .finish_non_exhaustive()
    }
}

/// `out[n, Σ widths]` = row-wise concatenation of `parts` (`(buffer, width)`), `n` rows.
fn concat(parts: &[(&[f32], usize)], n: usize, out: &mut [f32]) {
    let w: usize = parts.iter().map(|p| p.1).sum();
    for r in 0..n {
        let mut o = r * w;
        for &(buf, d) in parts {
            out[o..o + d].copy_from_slice(&buf[r * d..(r + 1) * d]);
            o += d;
        }
    }
}

/// `m` with every slot shifted down by `start` (its parameters seen as a slice from `start`).
fn localise(m: &Mlp, start: usize) -> Mlp {
    let mut m = m.clone();
    for l in &mut m.layers {
        l.weight.offset -= start;
        l.bias.offset -= start;
    }
    m
}

/// One extractor's part of [`ContextSac::forward_extractors`]: its buffers and caches.
struct Side<'a> {
    gru: Gru,
    emb: &'a Mlp,
    p: &'a [f32],
    h0: &'a [f32],
    gc: &'a mut GruCache,
    step: &'a mut GruCache,
    ec: &'a mut MlpCache,
    enc: &'a mut MlpCache,
    y: &'a mut [f32],
    h_extra: &'a mut [f32],
    yc: &'a mut [f32],
    hnc: &'a mut [f32],
    z: &'a mut [f32],
    zn: &'a mut [f32],
}

/// What both sides read: the GRU inputs, mask, lengths and the valid entries.
struct Shared<'a> {
    x: &'a [f32],
    x_extra: &'a [f32],
    mask: &'a [f32],
    lens: &'a [usize],
    vidx: &'a [usize],
    rows: usize,
    steps: usize,
    hd: usize,
    e: usize,
}

/// The GRU over the window from the stored state, the extra step from the final state, the
/// valid entries' outputs `yc` and next-step states `hnc` (the output of column k + 1 inside
/// the valid prefix, the extra step at the last valid column), and their embeddings.
fn run_side(io: Side<'_>, sh: &Shared<'_>) {
    let (b, t, hd, e) = (sh.rows, sh.steps, sh.hd, sh.e);
    let (n, inw, nv) = (b * t, sh.x.len() / (b * t), sh.vidx.len());
    io.gru.forward(
        io.p,
        sh.x,
        Some(&io.h0[..b * hd]),
        Some(sh.mask),
        b,
        t,
        &mut io.y[..n * hd],
        io.gc,
    );
    io.gru.step(
        io.p,
        &sh.x_extra[..b * inw],
        io.gc.final_hidden(),
        b,
        &mut io.h_extra[..b * hd],
        io.step,
    );
    for (i, &o) in sh.vidx.iter().enumerate() {
        let (r, k) = (o / t, o % t);
        io.yc[i * hd..(i + 1) * hd].copy_from_slice(&io.y[o * hd..(o + 1) * hd]);
        let src = if k + 1 < sh.lens[r] {
            &io.y[(o + 1) * hd..(o + 2) * hd]
        } else {
            &io.h_extra[r * hd..(r + 1) * hd]
        };
        io.hnc[i * hd..(i + 1) * hd].copy_from_slice(src);
    }
    io.z[..nv * e].copy_from_slice(io.emb.forward(io.p, &io.yc[..nv * hd], nv, io.ec));
    io.zn[..nv * e].copy_from_slice(io.emb.forward(io.p, &io.hnc[..nv * hd], nv, io.enc));
}

/// Rows per block below which [`encode_rows`] stops splitting.
const ENCODE_MIN_ROWS: usize = 64;

/// Which leading columns of input rows `stride` wide the GRU reads (`width ≤ stride`).
#[derive(Clone, Copy)]
struct Columns {
    stride: usize,
    width: usize,
}

/// The refresh encoder's work on the rows of `x[B, T, stride]` → `out[B, T, hd]`, the GRU
/// reading each step's first `width` columns: halves of at least [`ENCODE_MIN_ROWS`] rows in
/// parallel, each stepping through the `T` columns.
fn encode_rows(
    gru: Gru,
    p: &[f32],
    x: &[f32],
    out: &mut [f32],
    t: usize,
    cols: Columns,
    hd: usize,
) {
    let Columns { stride, width: inw } = cols;
    let b = x.len() / (t * stride).max(1);
    if b >= 2 * ENCODE_MIN_ROWS {
        let half = b / 2;
        let (xa, xb) = x.split_at(half * t * stride);
        let (oa, ob) = out.split_at_mut(half * t * hd);
        maple_nn::parallel::join(
            || encode_rows(gru, p, xa, oa, t, cols, hd),
            || encode_rows(gru, p, xb, ob, t, cols, hd),
        );
        return;
    }
    let mut cache = gru.cache(b, 1);
    let mut xt = vec![0.0f32; b * inw];
    let mut h = vec![0.0f32; b * hd];
    let mut hn = vec![0.0f32; b * hd];
    for k in 0..t {
        for r in 0..b {
            let o = (r * t + k) * stride;
            xt[r * inw..(r + 1) * inw].copy_from_slice(&x[o..o + inw]);
        }
        gru.step(p, &xt, &h, b, &mut hn, &mut cache);
        for r in 0..b {
            let o = (r * t + k) * hd;
            out[o..o + hd].copy_from_slice(&hn[r * hd..(r + 1) * hd]);
        }
        std::mem::swap(&mut h, &mut hn);
    }
}

/// `acc[i] += add[i]` over `acc`'s length.
fn add_into(acc: &mut [f32], add: &[f32]) {
    for (x, &y) in acc.iter_mut().zip(add) {
        *x += y;
    }
}

/// Whether two slices hold the same bits.
fn bits_eq(x: &[f32], y: &[f32]) -> bool {
    x.iter().zip(y).all(|(u, v)| u.to_bits() == v.to_bits())
}

impl ContextSac {
    /// Validates `cfg`, builds and initialises the networks (targets = critics), and allocates
    /// every buffer an update needs.
    pub fn new(cfg: ContextSacConfig, rng: &mut Rng) -> Result<Self, ContextSacError> {
        cfg.validate()?;
        let (s, a, hd, e) = (cfg.obs_dim, cfg.act_dim, cfg.rnn_hidden, cfg.embed_dim);
        let (b, t) = (cfg.batch_rows, cfg.horizon);
        let n = b * t;
        let mut policy = ParamArena::new();
        let p_gru = Gru::new(&mut policy, "policy_gru", cfg.extractor_in(), hd);
        let p_emb =
            Mlp::new(&mut policy, "policy_embed", hd, &[e], Activation::Tanh, Activation::Tanh);
        let actor_start = policy.len();
        let mut sizes = cfg.actor_hidden.clone();
        sizes.push(2 * a);
        // The width of the context the actor and critics read (0 with the context off).
        let ew = cfg.context_width();
        let actor =
            Mlp::new(&mut policy, "actor", ew + s, &sizes, Activation::Relu, Activation::Identity);
        let mut value = ParamArena::new();
        let v_gru = Gru::new(&mut value, "value_gru", cfg.extractor_in(), hd);
        let v_emb =
            Mlp::new(&mut value, "value_embed", hd, &[e], Activation::Tanh, Activation::Tanh);
        let critic_start = value.len();
        let mut csizes = cfg.critic_hidden.clone();
        csizes.push(1);
        let mk = |arena: &mut ParamArena, name: &str| {
            Mlp::new(arena, name, ew + s + a, &csizes, Activation::Relu, Activation::Identity)
        };
        let q1_start = value.len();
        let q1 = mk(&mut value, "q1");
        let q2_start = value.len();
        let q2 = mk(&mut value, "q2");
        let q = [q1, q2];
        let q_range = [q1_start..q2_start, q2_start..value.len()];
        // Initialisation order: policy GRU, policy embedding, actor, value GRU, value embedding,
        // Q1, Q2 — each from the caller's generator.
        p_gru.init_torch_default(&mut policy.data, rng);
        p_emb.init(&mut policy.data, Init::TorchLinear, rng);
        actor.init(&mut policy.data, Init::TorchLinear, rng);
        v_gru.init_torch_default(&mut value.data, rng);
        v_emb.init(&mut value.data, Init::TorchLinear, rng);
        for qj in &q {
            qj.init(&mut value.data, Init::TorchLinear, rng);
        }
        let target = value.clone();
        // Drawn after every MAPLE parameter, so the networks both share start the same.
        let vae = cfg.vae.as_ref().map(|v| {
            let policy = VaeHead::new(v, (s, a, hd, e), n, cfg.actor_lr, rng);
            let value = VaeHead::new(v, (s, a, hd, e), n, cfg.critic_lr, rng);
            Vaes {
                policy,
                value,
                last_policy: VaeLosses::default(),
                last_value: VaeLosses::default(),
            }
        });
        let caches = Caches {
            p_gru: p_gru.cache(b, t),
            v_gru: v_gru.cache(b, t),
            step: p_gru.cache(b, 1),
            step_v: v_gru.cache(b, 1),
            p_emb: p_emb.cache(n),
            v_emb: v_emb.cache(n),
            emb_next: p_emb.cache(n),
            emb_next_v: v_emb.cache(n),
            actor: actor.cache(n),
            actor_next: actor.cache(n),
            q: [q[0].cache(n), q[1].cache(n)],
            head: GaussianCache::new(n, a),
        };
        Ok(ContextSac {
            extractor_opt: Adam::new(AdamConfig::torch_adam(cfg.actor_lr), actor_start),
            actor_opt: Adam::new(AdamConfig::torch_adam(cfg.actor_lr), policy.len() - actor_start),
            value_opt: Adam::new(AdamConfig::torch_adam(cfg.critic_lr), value.len()),
            alpha_opt: Adam::new(AdamConfig::torch_adam(cfg.alpha_lr), 1),
            head: TanhGaussian(cfg.head),
            log_alpha: cfg.init_alpha.ln(),
            updates: 0,
            sc: Scratch::new(&cfg),
            nets: Nets {
                q_local: [localise(&q[0], q_range[0].start), localise(&q[1], q_range[1].start)],
                q_range,
                p_gru,
                p_emb,
                actor,
                v_gru,
                v_emb,
                q,
                actor_start,
                critic_start,
            },
            policy,
            value,
            target,
            caches,
            vae,
            profiling: false,
            profile: UpdateProfile::default(),
            cfg,
        })
    }

    /// Switches the timing of the update's parts on or off and resets the times
    /// ([`ContextSac::profile`]). Off by default; it adds two clock reads per part.
    pub fn set_profiling(&mut self, on: bool) {
        self.profiling = on;
        self.profile = UpdateProfile::default();
    }

    /// The update's parts timed since [`ContextSac::set_profiling`].
    pub fn profile(&self) -> UpdateProfile {
        self.profile
    }

    /// The configuration.
    pub fn config(&self) -> &ContextSacConfig {
        &self.cfg
    }

    /// Current temperature α.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Policy-side parameters: `policy_gru.*`, `policy_embed.fc0.*`, `actor.fc{i}.*`.
    pub fn policy_params(&self) -> &ParamArena {
        &self.policy
    }

    /// Value-side parameters: `value_gru.*`, `value_embed.fc0.*`, `q1.fc{i}.*`, `q2.fc{i}.*`.
    pub fn value_params(&self) -> &ParamArena {
        &self.value
    }

    /// Target parameters (same layout as [`ContextSac::value_params`]; only `q1.*`/`q2.*` are
    /// used and averaged).
    pub fn target_params(&self) -> &ParamArena {
        &self.target
    }

    // ---------------------------------------------------------------- acting

    /// Buffers for acting on up to `capacity` rows at once: one block of
    /// [`ACT_BLOCK_ROWS`] rows per thread of the pool (as many as `capacity` needs).
    pub fn act_scratch(&self, capacity: usize) -> ContextActScratch {
        let a = self.cfg.act_dim;
        let rows = capacity.clamp(1, ACT_BLOCK_ROWS);
        let tasks =
            maple_nn::parallel::threads().clamp(1, capacity.div_ceil(ACT_BLOCK_ROWS).max(1));
        let sampled = self.cfg.vae.as_ref().is_some_and(|v| v.policy_input == PolicyInput::Sample);
        ContextActScratch {
            capacity,
            eps: vec![0.0; capacity * a],
            eps_z: vec![0.0; if sampled { capacity * self.cfg.embed_dim } else { 0 }],
            logp: vec![0.0; capacity],
            z: vec![0.0; capacity * self.cfg.embed_dim],
            blocks: (0..tasks).map(|_| self.act_block(rows)).collect(),
        }
    }

    fn act_block(&self, rows: usize) -> ActBlock {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.embed_dim);
        let ew = e * self.cfg.context_factor();
        let ls = self.cfg.reads_posterior().then(|| {
            self.vae.as_ref().expect("the auxiliary task is built").policy.log_std_cache(rows)
        });
        ActBlock {
            x: vec![0.0; rows * self.cfg.extractor_in()],
            actor_in: vec![0.0; rows * (ew + s)],
            ctx: vec![0.0; if ls.is_some() { rows * ew } else { 0 }],
            ls,
            mean: vec![0.0; rows * a],
            log_std: vec![0.0; rows * a],
            gru: self.nets.p_gru.cache(rows, 1),
            emb: self.nets.p_emb.cache(rows),
            actor: self.nets.actor.cache(rows),
            head: GaussianCache::new(rows, a),
        }
    }

    /// The policy extractor's context `z = φ^π(h)` of `n` hidden states `[n, rnn_hidden]`
    /// (`[n, embed_dim]`): the embedding the actor reads (VariBAD-MAPLE: the posterior mean
    /// `μ`, from which the actor's input is built; [`PolicyInput`]).
    pub fn policy_context(&self, hidden: &[f32], n: usize) -> Vec<f32> {
        let mut cache = self.nets.p_emb.cache(n);
        let z = self.nets.p_emb.forward(
            &self.policy.data,
            &hidden[..n * self.cfg.rnn_hidden],
            n,
            &mut cache,
        );
        z[..n * self.cfg.embed_dim].to_vec()
    }

    /// Zero hidden states for `n` rows (an episode or trajectory start), `[n, rnn_hidden]`.
    pub fn initial_hidden(&self, n: usize) -> Vec<f32> {
        vec![0.0; n * self.cfg.rnn_hidden]
    }

    /// One policy step for `n` rows without allocating: the GRU consumes `(s_t, a_{t−1})` (and
    /// `r_{t−1}`, `last_reward[n]`, with [`ContextSacConfig::reward_input`]; unread otherwise)
    /// from `hidden = h_{t−1}` (`[n, rnn_hidden]`, as stored in the pools), writing `h_t` into
    /// `new_hidden`; the action is `tanh(μ)` (`deterministic`, evaluation) or a sample (model
    /// rollouts; `n·A` normal draws from `rng`), written into `action[n, A]`; returns
    /// `log π(a|·)` per row in `sc` ([`ContextActScratch::log_probs`]). With the auxiliary
    /// task's [`PolicyInput::Sample`] a sampled action also reads a sampled context
    /// `z̃ = μ + σ ε` (`n·E` more draws, after the action's), a deterministic one the mean `μ`;
    /// [`PolicyInput::MeanLogvar`] reads `[μ, log σ²]` either way.
    #[allow(clippy::too_many_arguments)]
    pub fn act_into(
        &self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        deterministic: bool,
        rng: &mut Rng,
        sc: &mut ContextActScratch,
        action: &mut [f32],
        new_hidden: &mut [f32],
    ) {
        let (s, a, hd) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden);
        assert!(n <= sc.capacity, "act_into: {n} rows, scratch holds {}", sc.capacity);
        let eps = if deterministic {
            None
        } else {
            rng.fill_normal(&mut sc.eps[..n * a]);
            Some(&sc.eps[..n * a])
        };
        let ez = n * self.cfg.embed_dim;
        let eps_z = if deterministic || sc.eps_z.is_empty() {
            None
        } else {
            rng.fill_normal(&mut sc.eps_z[..ez]);
            Some(&sc.eps_z[..ez])
        };
        let rows = ActRows {
            obs: &obs[..n * s],
            last_action: &last_action[..n * a],
            last_reward: &last_reward[..n],
            hidden: &hidden[..n * hd],
            eps,
            eps_z,
            action: &mut action[..n * a],
            new_hidden: &mut new_hidden[..n * hd],
            logp: &mut sc.logp[..n],
            z: &mut sc.z[..n * self.cfg.embed_dim],
        };
        self.act_rows(rows, &mut sc.blocks);
    }

    /// The extractors' input rows `x[n, extractor_in]`: `concat(s_t, a_{t−1})`, then `r_{t−1}`
    /// with [`ContextSacConfig::reward_input`].
    fn extractor_input(&self, obs: &[f32], last: &[f32], last_r: &[f32], n: usize, x: &mut [f32]) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        if self.cfg.reward_input {
            concat(&[(obs, s), (last, a), (last_r, 1)], n, x);
        } else {
            concat(&[(obs, s), (last, a)], n, x);
        }
    }

    /// One step of the value extractor's GRU for `n` rows, without allocating: consumes
    /// `(s_t, a_{t−1})` (and `r_{t−1}` with [`ContextSacConfig::reward_input`]) from
    /// `hidden = h^Q_{t−1}` (`[n, rnn_hidden]`) and writes `h^Q_t` into
    /// `new_hidden`. A model rollout stored in several windows needs it for the value
    /// extractor's state at each window's first step; nothing else of the critics runs.
    pub fn value_step_into(
        &self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        sc: &mut ContextActScratch,
        new_hidden: &mut [f32],
    ) {
        let (s, a, hd) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden);
        let blk = &mut sc.blocks[0];
        let mut r0 = 0;
        while r0 < n {
            let k = ACT_BLOCK_ROWS.min(n - r0);
            let r1 = r0 + k;
            self.extractor_input(
                &obs[r0 * s..r1 * s],
                &last_action[r0 * a..r1 * a],
                &last_reward[r0..r1],
                k,
                &mut blk.x,
            );
            self.nets.v_gru.step(
                &self.value.data,
                &blk.x[..k * self.cfg.extractor_in()],
                &hidden[r0 * hd..r1 * hd],
                k,
                &mut new_hidden[r0 * hd..r1 * hd],
                &mut blk.gru,
            );
            r0 = r1;
        }
    }

    /// Acts on `r` with one task per block buffer: the rows are split between the tasks at
    /// block boundaries, and each task goes through its rows one block at a time.
    fn act_rows(&self, r: ActRows<'_>, blocks: &mut [ActBlock]) {
        let (s, a, hd) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden);
        let n = r.logp.len();
        let nb = n.div_ceil(ACT_BLOCK_ROWS);
        let left_blocks = nb * (blocks.len() / 2) / blocks.len().max(1);
        if blocks.len() > 1 && left_blocks > 0 {
            let k = left_blocks * ACT_BLOCK_ROWS;
            let (bl, br) = blocks.split_at_mut(blocks.len() / 2);
            let (left, right) = r.split_at(k, s, a, hd);
            maple_nn::parallel::join(|| self.act_rows(left, bl), || self.act_rows(right, br));
            return;
        }
        let blk = &mut blocks[0];
        let mut r = r;
        while !r.logp.is_empty() {
            let k = ACT_BLOCK_ROWS.min(r.logp.len());
            let (head, rest) = r.split_at(k, s, a, hd);
            self.act_one_block(head, blk);
            r = rest;
        }
    }

    /// One block (at most [`ACT_BLOCK_ROWS`] rows): GRU step, embedding, actor, head.
    fn act_one_block(&self, r: ActRows<'_>, blk: &mut ActBlock) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.embed_dim);
        let ew = self.cfg.context_width();
        let n = r.logp.len();
        let p = &self.policy.data;
        self.extractor_input(r.obs, r.last_action, r.last_reward, n, &mut blk.x);
        let inw = self.cfg.extractor_in();
        self.nets.p_gru.step(p, &blk.x[..n * inw], r.hidden, n, r.new_hidden, &mut blk.gru);
        let z = self.nets.p_emb.forward(p, r.new_hidden, n, &mut blk.emb);
        r.z.copy_from_slice(&z[..n * e]);
        // The context the actor reads: μ, or (the auxiliary task) z̃ = μ + σ ε with sampled
        // actions under `Sample`, or [μ, log σ²] under `MeanLogvar`.
        let input = self.cfg.vae.as_ref().map(|v| v.policy_input);
        let posterior = match input {
            Some(PolicyInput::MeanLogvar) => true,
            Some(PolicyInput::Sample) => r.eps_z.is_some(),
            _ => false,
        };
        let ctx: &[f32] = match (posterior, self.vae.as_ref(), blk.ls.as_mut(), input) {
            (true, Some(v), Some(cache), Some(input)) => {
                let ls = v.policy.log_std_forward(r.new_hidden, n, cache);
                let eps = r.eps_z.unwrap_or(&[]);
                for i in 0..n {
                    let eps = eps.get(i * e..(i + 1) * e).unwrap_or(&[]);
                    let (mu, ls) = (&z[i * e..(i + 1) * e], &ls[i * e..(i + 1) * e]);
                    vae::read_one(input, mu, ls, eps, &mut blk.ctx, i);
                }
                &blk.ctx[..n * ew]
            }
            _ => z,
        };
        concat(&[(ctx, ew), (r.obs, s)], n, &mut blk.actor_in);
        let out = self.nets.actor.forward(p, &blk.actor_in[..n * (ew + s)], n, &mut blk.actor);
        split_halves(out, a, n, &mut blk.mean, &mut blk.log_std);
        let (mean, log_std) = (&blk.mean[..n * a], &blk.log_std[..n * a]);
        match r.eps {
            None => {
                self.head.deterministic(mean, r.action);
                self.head.log_prob(mean, log_std, r.action, n, a, r.logp);
            }
            Some(eps) => {
                self.head.sample(mean, log_std, eps, n, r.action, r.logp, &mut blk.head);
            }
        }
    }

    /// The deterministic policy step of [`ContextSac::act_into`] as an ONNX graph: inputs
    /// `observation [batch, S]`, `prev_action [batch, A]` (zero at an episode's start) and
    /// `hidden [batch, rnn_hidden]` (zero at the start); outputs `action [batch, A]` =
    /// `tanh(clip(μ))`, `next_hidden [batch, rnn_hidden]` (feed it back as `hidden`) and
    /// `context [batch, embed_dim]`, the embedding `z` the actor read (VariBAD-MAPLE: the
    /// posterior mean `μ`, which is what a deterministic step reads under
    /// [`PolicyInput::Sample`] and [`PolicyInput::Mean`]; under [`PolicyInput::MeanLogvar`] the
    /// actor reads `[μ, log σ²]`, the graph computing the `log σ` head too).
    pub fn onnx_policy_step(&self) -> OnnxGraph {
        let (s, a, hd, e) =
            (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden, self.cfg.embed_dim);
        let p = &self.policy.data;
        let mut g = OnnxGraph::new();
        let obs = g.input("observation", s, "s_t");
        let prev = g.input("prev_action", a, "a_{t-1}; zeros at the start of an episode");
        let h = g.input("hidden", hd, "policy GRU state h_{t-1}; zeros at the start of an episode");
        let x = if self.cfg.reward_input {
            let r = g.input("prev_reward", 1, "r_{t-1}; zero at the start of an episode");
            g.concat(&[&obs, &prev, &r])
        } else {
            g.concat(&[&obs, &prev])
        };
        let h1 = self.nets.p_gru.onnx_step(&mut g, p, &x, &h, "policy_gru");
        let z = self.nets.p_emb.onnx(&mut g, p, &h1, "policy_embed", 0..e);
        let actor_in = match (&self.vae, self.cfg.vae.as_ref().map(|v| v.policy_input)) {
            // VariBAD's input: [μ, log σ²] = [z, 2·log σ(h_t)].
            (Some(v), Some(PolicyInput::MeanLogvar)) => {
                let ls = v.policy.onnx_log_std(&mut g, &h1, "vae_policy_log_std");
                let two = g.constant("two", &[], vec![2.0]);
                let logvar = g.op("Mul", &[&ls, &two]);
                g.concat(&[&z, &logvar, &obs])
            }
            _ if self.cfg.context_width() > 0 => g.concat(&[&z, &obs]),
            _ => obs,
        };
        let mean = self.nets.actor.onnx(&mut g, p, &actor_in, "actor", 0..a);
        let action = self.head.onnx_deterministic(&mut g, &mean);
        g.output(&action, "action", a, "tanh(clip(mean)): the deterministic action a_t");
        g.output(&h1, "next_hidden", hd, "h_t: feed back as `hidden` at the next step");
        g.output(&z, "context", e, "the policy context z_t the actor read");
        g
    }

    /// [`ContextSac::act_into`] with fresh buffers: returns `(action[n, A], new_hidden[n, Hd])`.
    pub fn act(
        &self,
        obs: &[f32],
        last_action: &[f32],
        last_reward: &[f32],
        hidden: &[f32],
        n: usize,
        deterministic: bool,
        rng: &mut Rng,
    ) -> (Vec<f32>, Vec<f32>) {
        let mut sc = self.act_scratch(n);
        let mut action = vec![0.0; n * self.cfg.act_dim];
        let mut h = vec![0.0; n * self.cfg.rnn_hidden];
        self.act_into(
            obs,
            last_action,
            last_reward,
            hidden,
            n,
            deterministic,
            rng,
            &mut sc,
            &mut action,
            &mut h,
        );
        (action, h)
    }

    /// A [`SequenceEncoder`] running `which` extractor's GRU from zero over padded whole
    /// trajectories, for [`maple_data::EnvPool::refresh_hidden`]. It steps one column at a
    /// time, so its memory is `O(B·Hd)` whatever the trajectory length; blocks of rows run in
    /// parallel (rows are independent; each block steps through all columns on its own).
    pub fn encoder(&self, which: Extractor) -> impl SequenceEncoder + '_ {
        let (gru, p) = match which {
            Extractor::Policy => (self.nets.p_gru, &self.policy.data),
            Extractor::Value => (self.nets.v_gru, &self.value.data),
        };
        // The pool's rows are `(s, a_{t−1}, r_{t−1})`; without the reward input the GRU reads
        // the first `S + A` columns.
        let stride = self.cfg.obs_dim + self.cfg.act_dim + EXTRACTOR_INPUT_EXTRA;
        let (inw, hd) = (self.cfg.extractor_in(), self.cfg.rnn_hidden);
        move |x: &[f32], _lengths: &[usize], b: usize, t: usize, out: &mut [f32]| {
            let cols = Columns { stride, width: inw };
            encode_rows(gru, p, &x[..b * t * stride], &mut out[..b * t * hd], t, cols, hd);
        }
    }

    // ---------------------------------------------------------------- the update

    fn check_batch(&self, batch: &SequenceBatch) -> Result<(), ContextSacError> {
        let bad = |what: &'static str, reason: String| Err(ContextSacError::Batch { what, reason });
        let d = batch.dims;
        let c = &self.cfg;
        if d.obs_dim != c.obs_dim || d.act_dim != c.act_dim || d.hidden != c.rnn_hidden {
            return bad(
                "dims",
                format!(
                    "batch has S={} A={} hidden={}, agent S={} A={} hidden={}",
                    d.obs_dim, d.act_dim, d.hidden, c.obs_dim, c.act_dim, c.rnn_hidden
                ),
            );
        }
        if d.horizon == 0 || d.horizon > c.horizon {
            return bad(
                "horizon",
                format!("{} columns, agent built for 1..={}", d.horizon, c.horizon),
            );
        }
        if batch.rows == 0 || batch.rows > c.batch_rows {
            return bad(
                "rows",
                format!("{} rows, agent built for 1..={}", batch.rows, c.batch_rows),
            );
        }
        batch
            .check_shapes()
            .map_err(|e| ContextSacError::Batch { what: "shapes", reason: e.to_string() })?;
        let h = d.horizon;
        for r in 0..batch.rows {
            let v = &batch.valid[r * h..(r + 1) * h];
            if v.windows(2).any(|w| w[1] > 0.0 && w[0] <= 0.0) {
                return bad("valid", format!("row {r}: mask {v:?} is not a prefix (1…1 0…0)"));
            }
        }
        if batch.valid_count() == 0 {
            return bad("valid", "no valid entry".into());
        }
        Ok(())
    }

    /// Step 1: both GRUs over the window from the stored start states, the extra step, the
    /// embeddings now and next of the valid entries (the two extractors in parallel). Fills
    /// `x`, `mask`, `lens`, `vidx`, `y_*`, `yc_*`, `hnc_*`, `zp`, `zv`, `zpn`, `zvn` and the
    /// valid entries' batch data and noise (`*_c`).
    fn forward_extractors(&mut self, batch: &SequenceBatch) {
        let (s, a, hd, e) =
            (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.rnn_hidden, self.cfg.embed_dim);
        let (b, t) = (batch.rows, batch.dims.horizon);
        let n = b * t;
        let inw = self.cfg.extractor_in();
        let reward_input = self.cfg.reward_input;
        if reward_input {
            let parts =
                [(&batch.observations[..], s), (&batch.last_actions, a), (&batch.last_rewards, 1)];
            concat(&parts, n, &mut self.sc.x);
        } else {
            concat(&[(&batch.observations, s), (&batch.last_actions, a)], n, &mut self.sc.x);
        }
        let sc = &mut self.sc;
        let ca = &mut self.caches;
        sc.n_valid = 0;
        sc.vidx.clear();
        for r in 0..b {
            let l = batch.valid[r * t..(r + 1) * t].iter().filter(|&&v| v > 0.0).count();
            sc.lens[r] = l;
            sc.n_valid += l;
            sc.vidx.extend(r * t..r * t + l);
            let c = l.max(1) - 1;
            let o = r * t + c;
            sc.x_extra[r * inw..r * inw + s]
                .copy_from_slice(&batch.next_observations[o * s..(o + 1) * s]);
            sc.x_extra[r * inw + s..r * inw + s + a]
                .copy_from_slice(&batch.actions[o * a..(o + 1) * a]);
            if reward_input {
                // The extra step reads this column's reward as its previous reward.
                sc.x_extra[r * inw + s + a] = batch.rewards[o];
            }
        }
        for (m, &v) in sc.mask[..n].iter_mut().zip(&batch.valid[..n]) {
            *m = if v > 0.0 { 1.0 } else { 0.0 };
        }
        let vidx = &sc.vidx;
        gather_rows(&batch.observations, vidx, s, &mut sc.obs_c);
        gather_rows(&batch.actions, vidx, a, &mut sc.act_c);
        gather_rows(&batch.next_observations, vidx, s, &mut sc.next_c);
        gather_rows(&batch.rewards, vidx, 1, &mut sc.rew_c);
        gather_rows(&batch.terminals, vidx, 1, &mut sc.term_c);
        gather_rows(&sc.eps_next, vidx, a, &mut sc.eps_next_c);
        gather_rows(&sc.eps_pi, vidx, a, &mut sc.eps_pi_c);
        // With a context built from the posterior, the embeddings go to `mu_*` first.
        let post = sc.post;
        let (zp, zpn, zv, zvn) = if post {
            (&mut sc.mu_p, &mut sc.mun_p, &mut sc.mu_v, &mut sc.mun_v)
        } else {
            (&mut sc.zp, &mut sc.zpn, &mut sc.zv, &mut sc.zvn)
        };
        let shared = Shared {
            x: &sc.x[..n * inw],
            x_extra: &sc.x_extra,
            mask: &sc.mask[..n],
            lens: &sc.lens,
            vidx,
            rows: b,
            steps: t,
            hd,
            e,
        };
        let policy = Side {
            gru: self.nets.p_gru,
            emb: &self.nets.p_emb,
            p: &self.policy.data,
            h0: &batch.policy_hidden,
            gc: &mut ca.p_gru,
            step: &mut ca.step,
            ec: &mut ca.p_emb,
            enc: &mut ca.emb_next,
            y: &mut sc.y_p,
            h_extra: &mut sc.h_extra,
            yc: &mut sc.yc_p,
            hnc: &mut sc.hnc_p,
            z: zp,
            zn: zpn,
        };
        let value = Side {
            gru: self.nets.v_gru,
            emb: &self.nets.v_emb,
            p: &self.value.data,
            h0: &batch.value_hidden,
            gc: &mut ca.v_gru,
            step: &mut ca.step_v,
            ec: &mut ca.v_emb,
            enc: &mut ca.emb_next_v,
            y: &mut sc.y_v,
            h_extra: &mut sc.h_extra_v,
            yc: &mut sc.yc_v,
            hnc: &mut sc.hnc_v,
            z: zv,
            zn: zvn,
        };
        let sh = &shared;
        let t = tick(self.profiling);
        if self.cfg.context {
            maple_nn::parallel::join(|| run_side(policy, sh), || run_side(value, sh));
        }
        tock(&mut self.profile.gru_forward, t);
        if post && let Some(v) = self.vae.as_mut() {
            // The contexts the actor and the critics read, from each side's posterior.
            let t = tick(self.profiling);
            v.policy.read_contexts(
                &ReadInputs {
                    h: &sc.yc_p,
                    hn: &sc.hnc_p,
                    mu: &sc.mu_p,
                    mun: &sc.mun_p,
                    vidx: &sc.vidx,
                    steps: batch.dims.horizon,
                    lens: &sc.lens,
                },
                &mut sc.zp,
                &mut sc.zpn,
            );
            v.value.read_contexts(
                &ReadInputs {
                    h: &sc.yc_v,
                    hn: &sc.hnc_v,
                    mu: &sc.mu_v,
                    mun: &sc.mun_v,
                    vidx: &sc.vidx,
                    steps: batch.dims.horizon,
                    lens: &sc.lens,
                },
                &mut sc.zv,
                &mut sc.zvn,
            );
            tock(&mut self.profile.vae, t);
        }
        // The actor on the current inputs: the policy's parameters do not change before step 5,
        // and the target reuses most of its rows.
        let t = tick(self.profiling);
        self.actor_forward_current();
        tock(&mut self.profile.actor_forward, t);
    }

    /// The actor on `[z^π_t, s_t]` of every valid entry (cache `actor` and `actor_in` kept for
    /// the actor's backward), split into `mean` / `log_std`.
    fn actor_forward_current(&mut self) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        concat(&[(&sc.zp, e), (&sc.obs_c, s)], n, &mut sc.actor_in);
        let out = self.nets.actor.forward(
            &self.policy.data,
            &sc.actor_in[..n * (e + s)],
            n,
            &mut self.caches.actor,
        );
        split_halves(out, a, n, &mut sc.mean, &mut sc.log_std);
    }

    /// The actor's `(μ, log σ)` at `[z^π_{t+1}, s′_t]` of every valid entry into `mean_n` /
    /// `log_std_n`. Inside a row's valid prefix that input is usually the next column's
    /// current input (`z^π_{t+1}` is the embedding of the same GRU output, and `s′_t = s_{t+1}`
    /// in rollout windows and real chunks); where it is bitwise equal the current output is
    /// reused, and only the others (each row's last valid column at least) run the actor.
    fn actor_forward_next(&mut self) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        sc.extra.clear();
        for i in 0..n {
            let same = i + 1 < n
                && sc.vidx[i + 1] == sc.vidx[i] + 1
                && bits_eq(&sc.next_c[i * s..(i + 1) * s], &sc.obs_c[(i + 1) * s..(i + 2) * s])
                && bits_eq(&sc.zpn[i * e..(i + 1) * e], &sc.zp[(i + 1) * e..(i + 2) * e]);
            if same {
                sc.mean_n[i * a..(i + 1) * a].copy_from_slice(&sc.mean[(i + 1) * a..(i + 2) * a]);
                sc.log_std_n[i * a..(i + 1) * a]
                    .copy_from_slice(&sc.log_std[(i + 1) * a..(i + 2) * a]);
            } else {
                sc.extra.push(i);
            }
        }
        let k = sc.extra.len();
        if k == 0 {
            return;
        }
        for (j, &i) in sc.extra.iter().enumerate() {
            let row = &mut sc.actor_in_x[j * (e + s)..(j + 1) * (e + s)];
            row[..e].copy_from_slice(&sc.zpn[i * e..(i + 1) * e]);
            row[e..].copy_from_slice(&sc.next_c[i * s..(i + 1) * s]);
        }
        let out = self.nets.actor.forward(
            &self.policy.data,
            &sc.actor_in_x[..k * (e + s)],
            k,
            &mut self.caches.actor_next,
        );
        for (j, &i) in sc.extra.iter().enumerate() {
            let o = &out[j * 2 * a..(j + 1) * 2 * a];
            sc.mean_n[i * a..(i + 1) * a].copy_from_slice(&o[..a]);
            sc.log_std_n[i * a..(i + 1) * a].copy_from_slice(&o[a..]);
        }
    }

    /// Samples from the actor outputs of the valid entries (`next`: `(mean_n, log_std_n)` with
    /// the next-state noise into `(a_next, logp_next)`; else `(mean, log_std)` with the
    /// current-state noise into `(a_pi, logp)`, the head cache keeping what backward needs).
    /// Needs [`Self::forward_extractors`] (and [`Self::actor_forward_next`] for `next`).
    fn policy_sample(&mut self, next: bool) {
        let a = self.cfg.act_dim;
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let (mean, log_std, eps, act, logp) = if next {
            (&sc.mean_n, &sc.log_std_n, &sc.eps_next_c, &mut sc.a_next, &mut sc.logp_next)
        } else {
            (&sc.mean, &sc.log_std, &sc.eps_pi_c, &mut sc.a_pi, &mut sc.logp)
        };
        self.head.sample(
            &mean[..n * a],
            &log_std[..n * a],
            &eps[..n * a],
            n,
            &mut act[..n * a],
            &mut logp[..n],
            &mut self.caches.head,
        );
    }

    /// Step 2: the clipped Bellman target of the valid entries into `sc.y` (needs
    /// [`Self::forward_extractors`]). Returns its mean and the shares of entries clipped up to
    /// the lower bound and down to the upper bound.
    fn compute_target(&mut self, _batch: &SequenceBatch) -> (f32, f32, f32) {
        let (s, a, e) = (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width());
        self.actor_forward_next();
        self.policy_sample(true);
        let alpha = self.alpha();
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let w = e + s + a;
        concat(&[(&sc.zvn, e), (&sc.next_c, s), (&sc.a_next, a)], n, &mut sc.critic_in);
        let cin = &sc.critic_in[..n * w];
        let [c0, c1] = &mut self.caches.q;
        let [q0, q1] = &mut sc.q;
        let (nets, tp) = (&self.nets, &self.target.data);
        maple_nn::parallel::join(
            || q0[..n].copy_from_slice(nets.q[0].forward(tp, cin, n, c0)),
            || q1[..n].copy_from_slice(nets.q[1].forward(tp, cin, n, c1)),
        );
        let clips = sac_core::bellman_targets(
            &sc.rew_c[..n],
            &sc.term_c[..n],
            &sc.q[0][..n],
            &sc.q[1][..n],
            &sc.logp_next[..n],
            alpha,
            self.cfg.gamma,
            self.cfg.q_target_bounds,
            &mut sc.y[..n],
        );
        let sum: f64 = sc.y[..n].iter().map(|&y| y as f64).sum();
        let k = sc.n_valid as f64;
        ((sum / k) as f32, (clips.low as f64 / k) as f32, (clips.high as f64 / k) as f32)
    }

    /// Step 3 without the optimiser: zeroes the value gradients, then accumulates
    /// `∂[½(L1 + L2)]/∂θ_value` through both critics (in parallel), the value embedding and the
    /// value GRU. Returns `(L1, L2, mean Q1)` over the valid entries.
    fn critic_backward(&mut self, _batch: &SequenceBatch) -> (f32, f32, f32) {
        let (s, a, e, hd) =
            (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width(), self.cfg.rnn_hidden);
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let w = e + s + a;
        let inv = 1.0 / sc.n_valid as f32;
        concat(&[(&sc.zv, e), (&sc.obs_c, s), (&sc.act_c, a)], n, &mut sc.critic_in);
        self.value.zero_grad();
        let ParamArena { data, grad, .. } = &mut self.value;
        let nets = &self.nets;
        let (cin, y) = (&sc.critic_in[..n * w], &sc.y[..n]);
        // One critic: forward, loss, backward into its own gradient slice. Returns
        // (Σ (Q − y)², Σ Q).
        let one = |j: usize,
                   g: &mut [f32],
                   cache: &mut MlpCache,
                   dq: &mut [f32],
                   dcin: &mut [f32]|
         -> (f64, f64) {
            let p = &data[nets.q_range[j].clone()];
            let q = nets.q_local[j].forward(p, cin, n, cache);
            let (mut loss, mut qsum) = (0.0f64, 0.0f64);
            for i in 0..n {
                let d = q[i] - y[i];
                loss += (d as f64) * (d as f64);
                // ∂½(L1 + L2)/∂Q_j = (Q_j − y) / N_valid.
                dq[i] = d * inv;
                qsum += q[i] as f64;
            }
            nets.q_local[j].backward(p, g, cin, &dq[..n], cache, Some(&mut dcin[..n * w]));
            (loss, qsum)
        };
        let t = tick(self.profiling);
        let (_, g_critics) = grad.split_at_mut(nets.q_range[0].start);
        let (g0, g1) = g_critics.split_at_mut(nets.q_range[0].len());
        let [c0, c1] = &mut self.caches.q;
        let [dq0, dq1] = &mut sc.dq;
        let [dc0, dc1] = &mut sc.dcin;
        let ((l1, q1_sum), (l2, _)) = maple_nn::parallel::join(
            || one(0, g0, c0, dq0, dc0),
            || one(1, &mut g1[..nets.q_range[1].len()], c1, dq1, dc1),
        );
        let nv = sc.n_valid as f64;
        let losses = ((l1 / nv) as f32, (l2 / nv) as f32, (q1_sum / nv) as f32);
        tock(&mut self.profile.critics, t);
        if !self.cfg.context {
            return losses;
        }
        for i in 0..n {
            for k in 0..e {
                sc.dz[i * e + k] = sc.dcin[0][i * w + k] + sc.dcin[1][i * w + k];
            }
        }
        // VariBAD-MAPLE: the value extractor's reconstruction + KL term joins the critic loss;
        // the critics' gradient at the context they read goes on through it (unless
        // `VaeOnly`), and the head's `∂/∂μ` is then the embedding's whole output gradient.
        let t = tick(self.profiling && self.vae.is_some());
        if let Some(v) = self.vae.as_mut() {
            let rl = v.value.shared().then_some(&sc.dz[..n * e]);
            v.last_value = v.value.loss_and_backward(&sc.vae_inputs(Extractor::Value), rl);
        }
        tock(&mut self.profile.vae, t);
        let t = tick(self.profiling);
        let (p, g) = (&data[..], &mut grad[..]);
        let e = self.cfg.embed_dim;
        let dz = match &self.vae {
            Some(v) => &v.value.d_mu[..n * e],
            None => &sc.dz[..n * e],
        };
        self.nets.v_emb.backward(
            p,
            g,
            &sc.yc_v[..n * hd],
            dz,
            &mut self.caches.v_emb,
            Some(&mut sc.dh_c[..n * hd]),
        );
        if let Some(v) = &self.vae {
            add_into(&mut sc.dh_c[..n * hd], &v.value.d_h);
        }
        scatter_rows(&sc.dh_c, &sc.vidx, hd, &mut sc.dh[..sc.mask.len() * hd]);
        let nt = self.caches.v_gru.batch() * self.caches.v_gru.steps();
        self.nets.v_gru.backward(
            p,
            g,
            &sc.x[..nt * self.cfg.extractor_in()],
            &sc.dh[..nt * hd],
            None,
            &mut self.caches.v_gru,
            None,
            None,
        );
        tock(&mut self.profile.value_extractor_backward, t);
        losses
    }

    /// Step 4: the temperature update on the sample `ã` of the batch states that
    /// [`Self::policy_sample`] (with the current-state noise) left in scratch. Returns
    /// `(α loss, mean log π)` over the valid entries.
    fn alpha_step(&mut self, _batch: &SequenceBatch) -> (f32, f32) {
        let sc = &self.sc;
        let n = sc.vidx.len();
        let mean_logp = sc.logp[..n].iter().map(|&l| l as f64).sum::<f64>() / sc.n_valid as f64;
        let alpha_loss = sac_core::temperature_step(
            &mut self.log_alpha,
            &mut self.alpha_opt,
            mean_logp,
            self.cfg.target_entropy,
            self.cfg.auto_alpha,
        );
        (alpha_loss, mean_logp as f32)
    }

    /// Step 5 with the optimisers: [`Self::actor_backward`], then Adam on the actor and (unless
    /// frozen) the policy extractor. Returns the actor loss.
    fn actor_step(&mut self, batch: &SequenceBatch) -> f32 {
        let actor_loss = self.actor_backward(batch);
        let t = tick(self.profiling);
        let k = self.nets.actor_start;
        let ParamArena { data, grad, .. } = &mut self.policy;
        if self.cfg.context && !self.cfg.freeze_policy_extractor {
            self.extractor_opt.step(&mut data[..k], &grad[..k]);
        }
        self.actor_opt.step(&mut data[k..], &grad[k..]);
        if let Some(v) = self.vae.as_mut() {
            v.policy.step();
        }
        tock(&mut self.profile.optimisers, t);
        actor_loss
    }

    /// Step 5 without the optimiser (needs [`Self::policy_sample`]'s current-state sample still
    /// in the caches):
    /// zeroes the policy gradients and accumulates the actor loss's gradient through the actor,
    /// and (unless frozen) the policy embedding and GRU. Returns the actor loss.
    fn actor_backward(&mut self, _batch: &SequenceBatch) -> f32 {
        let (s, a, e, hd) =
            (self.cfg.obs_dim, self.cfg.act_dim, self.cfg.context_width(), self.cfg.rnn_hidden);
        let w = e + s + a;
        let alpha = self.alpha();
        let t = tick(self.profiling);
        let sc = &mut self.sc;
        let n = sc.vidx.len();
        let inv = 1.0 / sc.n_valid as f32;
        // z^v from step 1 (pre-critic-update), detached; the critics just updated.
        concat(&[(&sc.zv, e), (&sc.obs_c, s), (&sc.a_pi, a)], n, &mut sc.critic_in);
        {
            let cin = &sc.critic_in[..n * w];
            let [c0, c1] = &mut self.caches.q;
            let [q0, q1] = &mut sc.q;
            let (nets, vp) = (&self.nets, &self.value.data);
            maple_nn::parallel::join(
                || q0[..n].copy_from_slice(nets.q[0].forward(vp, cin, n, c0)),
                || q1[..n].copy_from_slice(nets.q[1].forward(vp, cin, n, c1)),
            );
        }
        let mut loss = 0.0f64;
        {
            let [dq0, dq1] = &mut sc.dq;
            sac_core::actor_min_q_gradients(
                alpha,
                &sc.logp[..n],
                &sc.q[0][..n],
                &sc.q[1][..n],
                inv,
                &mut dq0[..n],
                &mut dq1[..n],
                &mut sc.dlogp[..n],
                |t| loss += t as f64,
            );
        }
        {
            let [c0, c1] = &mut self.caches.q;
            let [dq0, dq1] = &sc.dq;
            let [dc0, dc1] = &mut sc.dcin;
            let (nets, vp) = (&self.nets, &self.value.data);
            maple_nn::parallel::join(
                || nets.q[0].backward_input_only(vp, &dq0[..n], c0, &mut dc0[..n * w]),
                || nets.q[1].backward_input_only(vp, &dq1[..n], c1, &mut dc1[..n * w]),
            );
        }
        for i in 0..n {
            for k in 0..a {
                let c = i * w + e + s + k;
                sc.da[i * a + k] = sc.dcin[0][c] + sc.dcin[1][c];
            }
        }
        self.head.backward(
            Some(&sc.da[..n * a]),
            Some(&sc.dlogp[..n]),
            &self.caches.head,
            &mut sc.dmean[..n * a],
            &mut sc.dlog_std[..n * a],
        );
        for r in 0..n {
            sc.dout[r * 2 * a..r * 2 * a + a].copy_from_slice(&sc.dmean[r * a..(r + 1) * a]);
            sc.dout[r * 2 * a + a..(r + 1) * 2 * a]
                .copy_from_slice(&sc.dlog_std[r * a..(r + 1) * a]);
        }
        tock(&mut self.profile.actor_backward, t);
        let t = tick(self.profiling);
        self.policy.zero_grad();
        let (p, g) = self.policy.split();
        let frozen = self.cfg.freeze_policy_extractor || !self.cfg.context;
        // The actor's gradient at the context it read goes on into the extractor unless the
        // extractor is frozen or learns from the auxiliary loss alone (`VaeOnly`).
        let through = !frozen && self.vae.as_ref().is_none_or(|v| v.policy.shared());
        let dain = if through { Some(&mut sc.dain[..n * (e + s)]) } else { None };
        self.nets.actor.backward(
            p,
            g,
            &sc.actor_in[..n * (e + s)],
            &sc.dout[..n * 2 * a],
            &mut self.caches.actor,
            dain,
        );
        tock(&mut self.profile.actor_backward, t);
        let t = tick(self.profiling);
        if through {
            for i in 0..n {
                sc.dz[i * e..(i + 1) * e].copy_from_slice(&sc.dain[i * (e + s)..i * (e + s) + e]);
            }
        }
        tock(&mut self.profile.policy_extractor_backward, t);
        // VariBAD-MAPLE: the policy extractor's reconstruction + KL term joins the actor loss
        // (with the extractor frozen, only its head and decoder learn from it); the actor's
        // gradient at its context goes on through it, and the head's `∂/∂μ` is then the
        // embedding's whole output gradient.
        let t = tick(self.profiling && self.vae.is_some());
        if let Some(v) = self.vae.as_mut() {
            let rl = through.then_some(&sc.dz[..n * e]);
            v.last_policy = v.policy.loss_and_backward(&sc.vae_inputs(Extractor::Policy), rl);
        }
        tock(&mut self.profile.vae, t);
        let t = tick(self.profiling);
        if !frozen {
            let e = self.cfg.embed_dim;
            let dz = match &self.vae {
                Some(v) => &v.policy.d_mu[..n * e],
                None => &sc.dz[..n * e],
            };
            self.nets.p_emb.backward(
                p,
                g,
                &sc.yc_p[..n * hd],
                dz,
                &mut self.caches.p_emb,
                Some(&mut sc.dh_c[..n * hd]),
            );
            if let Some(v) = &self.vae {
                add_into(&mut sc.dh_c[..n * hd], &v.policy.d_h);
            }
            let nt = self.caches.p_gru.batch() * self.caches.p_gru.steps();
            scatter_rows(&sc.dh_c, &sc.vidx, hd, &mut sc.dh[..nt * hd]);
            self.nets.p_gru.backward(
                p,
                g,
                &sc.x[..nt * self.cfg.extractor_in()],
                &sc.dh[..nt * hd],
                None,
                &mut self.caches.p_gru,
                None,
                None,
            );
        }
        tock(&mut self.profile.policy_extractor_backward, t);
        (loss / sc.n_valid as f64) as f32
    }

    /// One update on `batch` (see the module docs). Draws, from `rng`, `rows·H·A` normals for
    /// the next-state actions, then `rows·H·A` for the current-state actions; with the
    /// auxiliary task then `rows·H·E` for the value extractor's posterior sample and as many
    /// for the policy extractor's, and with [`PolicyInput::Sample`] then `rows·E` for the value
    /// side's extra-step samples and as many for the policy side's.
    pub fn update(
        &mut self,
        batch: &SequenceBatch,
        rng: &mut Rng,
    ) -> Result<ContextSacMetrics, ContextSacError> {
        self.check_batch(batch)?;
        let n = batch.rows * batch.dims.horizon * self.cfg.act_dim;
        rng.fill_normal(&mut self.sc.eps_next[..n]);
        rng.fill_normal(&mut self.sc.eps_pi[..n]);
        if let Some(v) = self.vae.as_mut() {
            // Then `rows·H·E` for the value extractor's posterior sample, and as many for the
            // policy extractor's.
            let k = batch.rows * batch.dims.horizon * self.cfg.embed_dim;
            rng.fill_normal(&mut v.value.eps[..k]);
            rng.fill_normal(&mut v.policy.eps[..k]);
            if self.cfg.vae.as_ref().is_some_and(|c| c.policy_input == PolicyInput::Sample) {
                let k = batch.rows * self.cfg.embed_dim;
                rng.fill_normal(&mut v.value.eps_extra[..k]);
                rng.fill_normal(&mut v.policy.eps_extra[..k]);
            }
        }
        Ok(self.update_with_noise(batch))
    }

    /// The update with the noise already in `sc.eps_next` / `sc.eps_pi`.
    fn update_with_noise(&mut self, batch: &SequenceBatch) -> ContextSacMetrics {
        // 1. Context: both extractors over the window.
        self.forward_extractors(batch);
        // 2. Target y (stop-gradient).
        let t = tick(self.profiling);
        let (target_q_mean, target_clipped_low, target_clipped_high) = self.compute_target(batch);
        tock(&mut self.profile.target, t);
        // 3. Critics + value extractor.
        let (qf1_loss, qf2_loss, q1_mean) = self.critic_backward(batch);
        let t = tick(self.profiling);
        let ParamArena { data, grad, .. } = &mut self.value;
        self.value_opt.step(data, grad);
        if let Some(v) = self.vae.as_mut() {
            v.value.step();
        }
        tock(&mut self.profile.optimisers, t);
        // 4./5. Temperature and actor (+ policy extractor) on one fresh sample ã, in the
        // configured order.
        let t = tick(self.profiling);
        self.policy_sample(false);
        tock(&mut self.profile.actor_forward, t);
        let (actor_loss, (alpha_loss, mean_logp)) = match self.cfg.update_order {
            UpdateOrder::CriticAlphaActor => {
                let alpha = self.alpha_step(batch);
                (self.actor_step(batch), alpha)
            }
            UpdateOrder::CriticActorAlpha => {
                let actor_loss = self.actor_step(batch);
                (actor_loss, self.alpha_step(batch))
            }
        };
        // 6. Polyak averaging of the target critics (the extractor part of `target` is unused).
        let t = tick(self.profiling);
        let c = self.nets.critic_start;
        sac_core::polyak_targets(&mut self.target.data[c..], &self.value.data[c..], self.cfg.tau);
        tock(&mut self.profile.optimisers, t);
        self.profile.updates += u64::from(self.profiling);
        self.updates += 1;
        ContextSacMetrics {
            qf1_loss,
            qf2_loss,
            q1_mean,
            target_q_mean,
            target_clipped_low,
            target_clipped_high,
            actor_loss,
            alpha: self.alpha(),
            alpha_loss,
            entropy: -mean_logp,
            valid: self.sc.n_valid,
            vae: self.vae.as_ref().map(|v| v.last_policy.mean_with(&v.last_value)),
        }
    }

    // ---------------------------------------------------------------- checkpoints

    /// Networks, targets, `log_alpha`, the config (`context_sac_config` JSON) and the update
    /// count. Adam moments are not saved.
    pub fn checkpoint(&self) -> Checkpoint {
        let mut ck = Checkpoint::new();
        ck.insert_arena("policy.", &self.policy);
        ck.insert_arena("value.", &self.value);
        ck.insert_arena("target.", &self.target);
        ck.insert("log_alpha", &[1], &[self.log_alpha]);
        if let Some(v) = &self.vae {
            ck.insert_arena("vae_policy.", &v.policy.arena);
            ck.insert_arena("vae_value.", &v.value.arena);
        }
        ck.metadata.insert(
            "context_sac_config".into(),
            serde_json::to_string(&self.cfg).unwrap_or_default(),
        );
        ck.metadata.insert("updates".into(), self.updates.to_string());
        ck
    }

    /// Writes [`ContextSac::checkpoint`] atomically to `path` (safetensors).
    pub fn save(&self, path: &Path) -> Result<(), ContextSacError> {
        self.checkpoint().save(path).map_err(ContextSacError::from)
    }

    /// Loads an agent saved by [`ContextSac::save`] (fresh optimiser state).
    pub fn load(path: &Path) -> Result<Self, ContextSacError> {
        let ck = Checkpoint::load(path)?;
        let json =
            ck.metadata.get("context_sac_config").ok_or_else(|| ContextSacError::Config {
                field: "context_sac_config",
                reason: format!("{} has no context_sac_config metadata", path.display()),
            })?;
        let cfg: ContextSacConfig =
            serde_json::from_str(json).map_err(|e| ContextSacError::Config {
                field: "context_sac_config",
                reason: format!("{}: {e}", path.display()),
            })?;
        let mut agent = ContextSac::new(cfg, &mut Rng::new(0))?;
        ck.load_arena("policy.", &mut agent.policy, path)?;
        ck.load_arena("value.", &mut agent.value, path)?;
        ck.load_arena("target.", &mut agent.target, path)?;
        if let Some(v) = agent.vae.as_mut() {
            ck.load_arena("vae_policy.", &mut v.policy.arena, path)?;
            ck.load_arena("vae_value.", &mut v.value.arena, path)?;
        }
        let (_, la) = ck.tensors.get("log_alpha").ok_or_else(|| ContextSacError::Config {
            field: "log_alpha",
            reason: format!("{} has no log_alpha tensor", path.display()),
        })?;
        agent.log_alpha = la[0];
        agent.updates = ck.metadata.get("updates").and_then(|u| u.parse().ok()).unwrap_or(0);
        Ok(agent)
    }

    /// Writes everything an [`update`](ContextSac::update) reads or writes into one file at
    /// `path` (atomically; [`maple_core::tensor_file`], kind [`STATE_KIND`]): the policy, value
    /// and target arenas (`policy.*`, `value.*`, `target.*`), `log_alpha`, the four Adam
    /// optimisers with their moments, step counts and hyper-parameters (`opt.extractor.*`,
    /// `opt.actor.*`, `opt.value.*`, `opt.alpha.*`), the update count (`updates`) and the
    /// config (`context_sac_config`, JSON). [`ContextSac::load_state`] then continues bitwise
    /// as if never interrupted, given the same batches and generator stream. The caller's
    /// generator is not part of the agent: save its state separately.
    pub fn save_state(&self, path: &Path) -> Result<(), ContextSacError> {
        let mut w = TensorFileWriter::new(STATE_KIND);
        crate::state::put_arena(&mut w, "policy.", &self.policy);
        crate::state::put_arena(&mut w, "value.", &self.value);
        crate::state::put_arena(&mut w, "target.", &self.target);
        w.tensor("log_alpha", &[1], std::slice::from_ref(&self.log_alpha));
        crate::state::put_adam(&mut w, "opt.extractor.", &self.extractor_opt);
        crate::state::put_adam(&mut w, "opt.actor.", &self.actor_opt);
        crate::state::put_adam(&mut w, "opt.value.", &self.value_opt);
        crate::state::put_adam(&mut w, "opt.alpha.", &self.alpha_opt);
        if let Some(v) = &self.vae {
            crate::state::put_arena(&mut w, "vae_policy.", &v.policy.arena);
            crate::state::put_arena(&mut w, "vae_value.", &v.value.arena);
            crate::state::put_adam(&mut w, "opt.vae_policy.", &v.policy.opt);
            crate::state::put_adam(&mut w, "opt.vae_value.", &v.value.opt);
        }
        crate::state::put_config(&mut w, "context_sac_config", &self.cfg).map_err(|e| {
            ContextSacError::Config { field: "context_sac_config", reason: e.to_string() }
        })?;
        w.meta("updates", self.updates.to_string());
        Ok(w.write(path)?)
    }

    /// Restores an agent written by [`ContextSac::save_state`]. A damaged or truncated file, a
    /// file of another kind (a plain-SAC state, an inference checkpoint from
    /// [`ContextSac::save`]) or one whose tensors do not fit its config is an error.
    pub fn load_state(path: &Path) -> Result<Self, ContextSacError> {
        let mut f = TensorFile::open(path)?;
        f.expect_kind(STATE_KIND)?;
        let cfg: ContextSacConfig = crate::state::get_config(&f, "context_sac_config")?;
        let mut agent = ContextSac::new(cfg, &mut Rng::new(0))?;
        crate::state::get_arena(&mut f, "policy.", &mut agent.policy)?;
        crate::state::get_arena(&mut f, "value.", &mut agent.value)?;
        crate::state::get_arena(&mut f, "target.", &mut agent.target)?;
        f.read_into("log_alpha", &[1], std::slice::from_mut(&mut agent.log_alpha))?;
        crate::state::get_adam(&mut f, "opt.extractor.", &mut agent.extractor_opt)?;
        crate::state::get_adam(&mut f, "opt.actor.", &mut agent.actor_opt)?;
        crate::state::get_adam(&mut f, "opt.value.", &mut agent.value_opt)?;
        crate::state::get_adam(&mut f, "opt.alpha.", &mut agent.alpha_opt)?;
        if let Some(v) = agent.vae.as_mut() {
            crate::state::get_arena(&mut f, "vae_policy.", &mut v.policy.arena)?;
            crate::state::get_arena(&mut f, "vae_value.", &mut v.value.arena)?;
            crate::state::get_adam(&mut f, "opt.vae_policy.", &mut v.policy.opt)?;
            crate::state::get_adam(&mut f, "opt.vae_value.", &mut v.value.opt)?;
        }
        agent.updates = f.parse("updates")?;
        Ok(agent)
    }
}

#[cfg(test)]
mod tests;
