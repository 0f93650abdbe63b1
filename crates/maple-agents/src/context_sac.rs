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
//! [`UpdateOrder::CriticActorAlpha`]: crate::sac_core::UpdateOrder::CriticActorAlpha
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
//! **Files.** `config.rs` the hyper-parameters; `act.rs` acting, the refresh encoder and the
//! ONNX step; `extractors.rs` step 1; `critic.rs` steps 2–3; `actor.rs` step 5 (and the
//! actor's forward of step 1); `update.rs` the update in order (checks, noise, steps 4 and 6);
//! `scratch.rs` the networks' layout, the buffers and caches; `profile.rs` the optional clock
//! of the parts; `io.rs` checkpoints and training states; `vae.rs` VariBAD-MAPLE's auxiliary
//! task.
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

use maple_core::Rng;
use maple_core::tensor_file::TensorFileError;
use maple_nn::{Adam, AdamConfig, ParamArena, TanhGaussian};

pub mod vae;
use vae::VaeHead;
pub use vae::{PolicyInput, VaeGradient, VaeScaling};
pub use vae::{VaeConfig, VaeLosses};
mod act;
mod actor;
mod config;
mod critic;
mod extractors;
mod io;
mod profile;
mod scratch;
mod update;

pub use act::{ACT_BLOCK_ROWS, ContextActScratch};
pub use config::{ContextSacConfig, q_target_bounds};
pub use profile::UpdateProfile;
use profile::{Part, Profiler};
use scratch::{Caches, Nets, Scratch};
pub use update::ContextSacMetrics;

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
    profiler: Profiler,
}

/// Both extractors' auxiliary heads and their last losses.
struct Vaes {
    policy: VaeHead,
    value: VaeHead,
    last_policy: VaeLosses,
    last_value: VaeLosses,
}

impl Vaes {
    /// Both heads for `cfg`'s extractors (policy, then value: each at its side's learning
    /// rate, drawn from `rng` in that order), with buffers for the batch's entries.
    fn new(v: &VaeConfig, cfg: &ContextSacConfig, rng: &mut Rng) -> Self {
        let dims = (cfg.obs_dim, cfg.act_dim, cfg.rnn_hidden, cfg.embed_dim);
        let n = cfg.batch_rows * cfg.horizon;
        let policy = VaeHead::new(v, dims, n, cfg.actor_lr, rng);
        let value = VaeHead::new(v, dims, n, cfg.critic_lr, rng);
        Vaes { policy, value, last_policy: VaeLosses::default(), last_value: VaeLosses::default() }
    }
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

/// `acc[i] += add[i]` over `acc`'s length.
pub(super) fn add_into(acc: &mut [f32], add: &[f32]) {
    for (x, &y) in acc.iter_mut().zip(add) {
        *x += y;
    }
}

/// Whether two slices hold the same bits.
pub(super) fn bits_eq(x: &[f32], y: &[f32]) -> bool {
    x.iter().zip(y).all(|(u, v)| u.to_bits() == v.to_bits())
}

impl ContextSac {
    /// Validates `cfg`, builds and initialises the networks (targets = critics), and allocates
    /// every buffer an update needs.
    pub fn new(cfg: ContextSacConfig, rng: &mut Rng) -> Result<Self, ContextSacError> {
        cfg.validate()?;
        let (nets, mut policy, mut value) = Nets::new(&cfg);
        nets.init(&mut policy, &mut value, rng);
        let target = value.clone();
        // Drawn after every MAPLE parameter, so the networks both share start the same.
        let vae = cfg.vae.as_ref().map(|v| Vaes::new(v, &cfg, rng));
        let actor_start = nets.actor_start;
        Ok(ContextSac {
            extractor_opt: Adam::new(AdamConfig::torch_adam(cfg.actor_lr), actor_start),
            actor_opt: Adam::new(AdamConfig::torch_adam(cfg.actor_lr), policy.len() - actor_start),
            value_opt: Adam::new(AdamConfig::torch_adam(cfg.critic_lr), value.len()),
            alpha_opt: Adam::new(AdamConfig::torch_adam(cfg.alpha_lr), 1),
            head: TanhGaussian(cfg.head),
            log_alpha: cfg.init_alpha.ln(),
            updates: 0,
            sc: Scratch::new(&cfg),
            caches: Caches::new(&nets, &cfg),
            nets,
            policy,
            value,
            target,
            vae,
            profiler: Profiler::default(),
            cfg,
        })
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
}

#[cfg(test)]
mod tests;
