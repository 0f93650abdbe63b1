//! The settings of an offline run ([`RunConfig`]) in four typed parts — the loop's schedule,
//! the model rollouts, the SAC agent every algorithm shares, MAPLE's context extractors — and
//! the two presets. In `config.toml` (and in `--set` keys) the parts are one flat table: a key
//! is its field's name (`horizon`, `penalty.members`).

use maple_dynamics::{MemberSet, Penalty};
use maple_env::Task;
use maple_env::termination::Variant;
use serde::{Deserialize, Serialize};

use crate::error::RunError;
use crate::rollout::{ModelChoice, RewardClip, RolloutConfig};

/// Which reference the constants follow (docs/MAPLE.md, "Presets").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// The paper's appendix: penalty clip 40, one dynamics member per rollout trajectory.
    #[default]
    Paper,
    /// The official code: clip 20, a fresh elite per sample per step.
    Official,
}

/// Every setting of an offline run (defaults: [`RunConfig::paper`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// The preset these values started from.
    pub preset: Preset,
    /// Epochs, evaluation, checkpoints, the divergence guard, the seed.
    #[serde(flatten)]
    pub schedule: Schedule,
    /// The model rollouts (unused by `sac-offline`).
    #[serde(flatten)]
    pub model: ModelRollouts,
    /// The SAC agent and its batches (every algorithm).
    #[serde(flatten)]
    pub sac: SacSettings,
    /// MAPLE's context extractors (unused by the plain-SAC algorithms).
    #[serde(flatten)]
    pub context: ContextSettings,
    /// The comparison suite's tables (each present for its own algorithm only).
    #[serde(flatten)]
    pub baselines: crate::config::baselines::BaselineSettings,
}

/// The epoch loop's schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// Epochs. Reference: 1000 (halfcheetah-medium-expert 2000).
    pub epochs: usize,
    /// SAC updates per epoch. Reference: 1000.
    pub updates_per_epoch: usize,
    /// Deterministic evaluation episodes per epoch (0 = no evaluation). Reference: 10.
    pub eval_episodes: usize,
    /// Evaluate after every this many epochs and after the last (other rows have NaN `eval/*`).
    /// Reference: 1 (every epoch).
    #[serde(default = "default_eval_every")]
    pub eval_every: usize,
    /// Step cap of an evaluation episode. Reference: 1000.
    pub eval_max_steps: usize,
    /// The run's seed (split as in [`crate::run`]'s docs).
    pub seed: u64,
    /// Write a resume checkpoint every this many epochs (and after the last; 0 = only after
    /// the last). Default 10.
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: usize,
    /// Divergence bound on `|train/q1_mean|` and `|train/target_q_mean|`. Default 1e6: with
    /// γ = 0.99 a Q of 1e6 needs per-step rewards near 1e4, far beyond any D4RL locomotion
    /// reward (≤ 10) minus its penalty (λ·clip ≤ 200).
    #[serde(default = "default_q_abs_limit")]
    pub q_abs_limit: f64,
}

/// The model rollouts of each epoch and the buffer they fill.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelRollouts {
    /// Model rollouts started per epoch. Reference: 50,000.
    pub rollout_batch: usize,
    /// Rollout horizon `H`: model steps per start. Reference: 10.
    pub horizon: usize,
    /// The window length of both pools and of the extractors' back-propagation through time
    /// (truncated BPTT): a rollout of `H` steps is stored as `⌈H / window⌉` windows, each with
    /// both extractors' hidden states at its first step. Unset (the references, MAPLE) = `H`,
    /// one window per rollout; `varibad` sets VariBAD's 50.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bptt_window: Option<usize>,
    /// Penalty coefficient λ. Reference: 0.25.
    pub lambda: f32,
    /// Clip of the penalty `U` (paper 40, official 20).
    pub penalty_clip: f32,
    /// The penalty `U(s, a)`: the max std norm over the elites (paper) or all members
    /// (official).
    pub penalty: Penalty,
    /// Model-pool capacity in windows (FIFO). Reference: 250,000.
    pub model_pool_rows: usize,
    /// Dynamics member per trajectory (paper) or per step (official).
    pub model_choice: ModelChoice,
    /// The model-reward clip.
    pub reward_clip: RewardClip,
    /// The termination rule of model rollouts.
    pub termination: Variant,
    /// Clip imagined states to the widened data range (MAPLE, both codes); MOPO does not.
    #[serde(default = "yes")]
    pub state_clip: bool,
}

impl Schedule {
    /// The run's updates: `epochs · updates_per_epoch` (the length of the cosine schedules).
    pub fn total_updates(&self) -> u64 {
        (self.epochs * self.updates_per_epoch) as u64
    }
}

impl SacSettings {
    /// The actor's learning rate: `actor_lr`, else `lr`.
    pub fn actor_rate(&self) -> f32 {
        self.actor_lr.unwrap_or(self.lr)
    }

    /// The cosine schedule's length for the actor (`Some(total updates)` with
    /// `actor_lr_cosine`, at least 1), or `None`.
    pub fn actor_decay(&self, schedule: &Schedule) -> Option<u64> {
        self.actor_lr_cosine.then(|| schedule.total_updates().max(1))
    }
}

impl ModelRollouts {
    /// The pools' window length: [`ModelRollouts::bptt_window`], or `H` when unset.
    pub fn window(&self) -> usize {
        self.bptt_window.unwrap_or(self.horizon)
    }

    /// Windows one rollout fills: `⌈H / window⌉`.
    pub fn windows_per_rollout(&self) -> usize {
        self.horizon.div_ceil(self.window().max(1))
    }
}

/// The SAC agent's settings shared by every algorithm, and its batches.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacSettings {
    /// Fraction of real rows in a batch, in `[0, 1]`. Reference: 0.05.
    pub real_ratio: f64,
    /// Windows (MAPLE) or transitions (plain SAC) per batch. Reference: 256.
    pub batch_rows: usize,
    /// Hidden widths of the actor and of each critic. Reference: `[256, 256]`.
    pub mlp_hidden: Vec<usize>,
    /// Target entropy H̄. Official: −3 on every task.
    pub target_entropy: f32,
    /// Adam learning rate of the actor, the critics and α. Reference: 3e-4.
    #[serde(default = "default_lr")]
    pub lr: f32,
    /// The actor's own learning rate (COMBO, MOBILE: 1e-4); unset = `lr`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actor_lr: Option<f32>,
    /// α's own learning rate (COMBO, MOBILE: 1e-4); unset = `lr`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha_lr: Option<f32>,
    /// Anneal the actor's learning rate to 0 over the run's updates by a cosine (COMBO, MOBILE,
    /// IQL). Default off.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub actor_lr_cosine: bool,
}

/// MAPLE's context extractors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContextSettings {
    /// GRU width of both extractors. Reference: 128.
    pub rnn_hidden: usize,
    /// Width of the tanh embedding `z` each extractor ends in. Reference: 16 (Table 1; App.
    /// D.1 recommends 128 or more on HalfCheetah). Written to `config.toml` only when it is not
    /// 16, so the run ids of requests from before the setting existed do not change.
    #[serde(default = "default_embed_dim", skip_serializing_if = "is_default_embed_dim")]
    pub embed_dim: usize,
    /// Refresh the env pool's hidden states when `epoch % refresh_every == 0`. Reference: 4.
    pub refresh_every: usize,
    /// Keep the policy extractor at its initialisation (reproduces the official code's bug).
    pub freeze_policy_extractor: bool,
    /// Both extractors also read the previous reward, `(s_t, a_{t−1}, r_{t−1})` — VariBAD's
    /// encoder input; `varibad` sets it. Default false: MAPLE's `(s_t, a_{t−1})` (written to
    /// `config.toml` only when set, so earlier run ids stay).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub reward_input: bool,
    /// VariBAD's auxiliary task (`varibad-maple`, `varibad`; `[settings.vae]` in
    /// `config.toml`, `--set vae.kl_weight=…`): absent for every other algorithm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vae: Option<maple_agents::context_sac::VaeConfig>,
}

fn default_checkpoint_every() -> usize {
    10
}

fn default_eval_every() -> usize {
    1
}

/// Top-level settings that `config.toml` leaves out while they hold their default (so that run
/// ids from before they existed stay the same); `--set` may still set them.
pub const SKIPPED_AT_DEFAULT: &[&str] = &["embed_dim"];

fn default_embed_dim() -> usize {
    16
}

fn is_default_embed_dim(v: &usize) -> bool {
    *v == default_embed_dim()
}

fn default_lr() -> f32 {
    3e-4
}

fn default_q_abs_limit() -> f64 {
    1e6
}

fn yes() -> bool {
    true
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig::paper()
    }
}

/// Ensemble members of the reduced budget (`--reduced`, `reduced=True`) unless named.
pub const REDUCED_MEMBERS: usize = 5;

/// The cap on the reduced budget's ensemble fit (epochs) unless named (the quickstart's).
pub const REDUCED_FIT_EPOCHS: usize = 8;

impl RunConfig {
    /// The paper preset: clip 40, a member per trajectory, the penalty over the elites, the
    /// two-sided state bound of D.2; the rest as the official code.
    pub fn paper() -> Self {
        RunConfig {
            preset: Preset::Paper,
            schedule: Schedule {
                epochs: 1000,
                updates_per_epoch: 1000,
                eval_episodes: 10,
                eval_every: default_eval_every(),
                eval_max_steps: 1000,
                seed: 88,
                checkpoint_every: default_checkpoint_every(),
                q_abs_limit: default_q_abs_limit(),
            },
            model: ModelRollouts {
                rollout_batch: 50_000,
                horizon: 10,
                bptt_window: None,
                lambda: 0.25,
                penalty_clip: 40.0,
                // Appendix E: 20 models are trained and "the 14 selected models" learn the
                // policy.
                penalty: Penalty::MaxStdNorm { members: MemberSet::Elites },
                model_pool_rows: maple_data::pools::MODEL_POOL_ROWS,
                model_choice: ModelChoice::PerTrajectory,
                reward_clip: RewardClip::Official { lower_scale: 1.0 },
                // D.2: truncate outside [−100, 100], two-sided for every task.
                termination: Variant::Paper,
                state_clip: true,
            },
            sac: SacSettings {
                real_ratio: 0.05,
                batch_rows: 256,
                mlp_hidden: vec![256, 256],
                target_entropy: -3.0,
                lr: default_lr(),
                actor_lr: None,
                alpha_lr: None,
                actor_lr_cosine: false,
            },
            context: ContextSettings {
                rnn_hidden: 128,
                embed_dim: default_embed_dim(),
                refresh_every: 4,
                freeze_policy_extractor: false,
                reward_input: false,
                vae: None,
            },
            baselines: Default::default(),
        }
    }

    /// The official preset: clip 20, a fresh elite per step, the penalty over all 20 members
    /// and the official termination test (Hopper's bound one-sided).
    pub fn official() -> Self {
        let mut c = RunConfig::paper();
        c.preset = Preset::Official;
        c.model.penalty_clip = 20.0;
        c.model.model_choice = ModelChoice::PerStep;
        c.model.penalty = Penalty::MaxStdNorm { members: MemberSet::All };
        c.model.termination = Variant::MapleOfficial;
        c
    }

    /// The preset's defaults.
    pub fn from_preset(p: Preset) -> Self {
        match p {
            Preset::Paper => RunConfig::paper(),
            Preset::Official => RunConfig::official(),
        }
    }

    /// A reduced budget for smoke runs on a laptop: 2 epochs × 50 updates, 1000 rollouts into
    /// a 10,000-window pool, 64-wide GRUs and `[64, 64]` MLPs, 2 evaluation episodes of at most
    /// 200 steps. Every other setting (penalty, clips, mixing, refresh) is kept. The ensemble's
    /// part of the reduced budget is [`REDUCED_MEMBERS`] members fitted for at most
    /// [`REDUCED_FIT_EPOCHS`] epochs (applied by the run request, which owns the fit settings).
    pub fn reduced(mut self) -> Self {
        self.schedule.epochs = 2;
        self.schedule.updates_per_epoch = 50;
        self.schedule.eval_episodes = 2;
        self.schedule.eval_max_steps = 200;
        self.model.rollout_batch = 1000;
        self.model.model_pool_rows = 10_000;
        self.context.rnn_hidden = 64;
        self.sac.mlp_hidden = vec![64, 64];
        self
    }

    /// Checks every field; the message says what a valid value is.
    pub fn validate(&self) -> Result<(), RunError> {
        self.check_counts()?;
        self.check_penalty_and_shapes()?;
        self.check_rates()
    }

    /// The counts and widths that must be positive.
    fn check_counts(&self) -> Result<(), RunError> {
        let bad = |field, value: String, why| Err(RunError::Config { field, value, why });
        let (s, m, a, c) = (&self.schedule, &self.model, &self.sac, &self.context);
        for (f, v) in [
            ("epochs", s.epochs),
            ("updates_per_epoch", s.updates_per_epoch),
            ("rollout_batch", m.rollout_batch),
            ("horizon", m.horizon),
            ("model_pool_rows", m.model_pool_rows),
            ("batch_rows", a.batch_rows),
            ("refresh_every", c.refresh_every),
            ("eval_max_steps", s.eval_max_steps),
            ("eval_every", s.eval_every),
            ("rnn_hidden", c.rnn_hidden),
            ("embed_dim", c.embed_dim),
        ] {
            if v == 0 {
                return bad(f, "0".into(), "must be positive");
            }
        }
        Ok(())
    }

    /// The data ratio, the penalty, the networks' widths and the rollout windows.
    fn check_penalty_and_shapes(&self) -> Result<(), RunError> {
        let bad = |field, value: String, why| Err(RunError::Config { field, value, why });
        let (m, a) = (&self.model, &self.sac);
        if !(0.0..=1.0).contains(&a.real_ratio) {
            return bad("real_ratio", a.real_ratio.to_string(), "must lie in [0, 1]");
        }
        if !(m.lambda.is_finite() && m.lambda >= 0.0) {
            return bad("lambda", m.lambda.to_string(), "must be finite and >= 0");
        }
        if !(m.penalty_clip.is_finite() && m.penalty_clip > 0.0) {
            return bad("penalty_clip", m.penalty_clip.to_string(), "must be finite and > 0");
        }
        if a.mlp_hidden.is_empty() || a.mlp_hidden.contains(&0) {
            return bad(
                "mlp_hidden",
                format!("{:?}", a.mlp_hidden),
                "need at least one positive width",
            );
        }
        if m.bptt_window.is_some_and(|w| w == 0 || w > m.horizon) {
            return bad(
                "bptt_window",
                format!("{:?}", m.bptt_window),
                "must lie in 1..=horizon (unset: one window per rollout)",
            );
        }
        if m.rollout_batch * m.windows_per_rollout() > m.model_pool_rows {
            return bad(
                "rollout_batch",
                m.rollout_batch.to_string(),
                "times the windows per rollout (horizon / bptt_window) must not exceed \
                 model_pool_rows (one epoch's rollouts would overwrite themselves)",
            );
        }
        Ok(())
    }

    /// The learning rate, the divergence limit, the entropy target and the VAE's weights.
    fn check_rates(&self) -> Result<(), RunError> {
        let bad = |field, value: String, why| Err(RunError::Config { field, value, why });
        let (s, a, c) = (&self.schedule, &self.sac, &self.context);
        for (field, lr) in [("lr", Some(a.lr)), ("actor_lr", a.actor_lr), ("alpha_lr", a.alpha_lr)]
        {
            if let Some(lr) = lr
                && !(lr.is_finite() && lr > 0.0)
            {
                return bad(field, lr.to_string(), "must be finite and > 0");
            }
        }
        if s.q_abs_limit.is_nan() || s.q_abs_limit <= 0.0 {
            return bad("q_abs_limit", s.q_abs_limit.to_string(), "must be positive");
        }
        if !a.target_entropy.is_finite() {
            return bad("target_entropy", a.target_entropy.to_string(), "must be finite");
        }
        if let Some((field, value)) = c.vae.as_ref().and_then(|v| v.invalid()) {
            return bad(
                field,
                value,
                "the VAE's weights must be finite and >= 0, its widths positive",
            );
        }
        Ok(())
    }

    /// The rollout settings for `task`.
    pub fn rollout_config(&self, task: Task) -> RolloutConfig {
        let m = &self.model;
        RolloutConfig {
            task,
            termination: m.termination,
            horizon: m.horizon,
            window: m.bptt_window,
            lambda: m.lambda,
            penalty_clip: m.penalty_clip,
            model_choice: m.model_choice,
            reward_clip: m.reward_clip,
        }
    }
}

#[cfg(test)]
mod tests;
