//! The context-aware SAC's hyper-parameters and their checks.

use super::ContextSacError;
use super::VaeConfig;
use crate::sac_core::UpdateOrder;
use maple_nn::GaussianHeadConfig;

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
    /// VariBAD-MAPLE's auxiliary task ([`vae`](super::vae)): a Gaussian posterior over each extractor's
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
    /// [`PolicyInput::MeanLogvar`](super::PolicyInput::MeanLogvar)), or 0 with [`ContextSacConfig::context`] off.
    pub fn context_width(&self) -> usize {
        if self.context { self.embed_dim * self.context_factor() } else { 0 }
    }

    /// Numbers per embedding unit the actor and the critics read ([`VaeConfig::context_factor`];
    /// 1 without the auxiliary task).
    pub(super) fn context_factor(&self) -> usize {
        self.vae.as_ref().map_or(1, VaeConfig::context_factor)
    }

    /// Whether the actor and the critics read a context built from the posterior rather than
    /// the embedding itself ([`VaeConfig::reads_posterior`]).
    pub(super) fn reads_posterior(&self) -> bool {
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
        let rates = [self.actor_lr, self.critic_lr, self.alpha_lr, self.init_alpha];
        if let Err((f, why)) = crate::sac_core::check_rates(self.tau, rates) {
            return bad(f, why);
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
