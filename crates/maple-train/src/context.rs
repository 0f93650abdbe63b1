//! Appendix F.5: what the policy's context `z` knows about the dynamics.
//!
//! * [`model_experiment`] — dataset states rolled out `H` steps inside the ensemble with **each
//!   member fixed** for the whole trajectory (`RolloutStarts::members`), under the run's own
//!   termination rule ([`ModelExperimentSettings::termination`]); per step and member the
//!   statistic `y` of the context ([`Statistic`]) and, per step, how well the members' contexts
//!   separate ([`separability`]: between-member over within-member variance of `z`), so
//!   "separable after k steps" is a number ([`ModelExperiment::separable_after`]).
//! * [`deployment_trace`] — one episode in the real task (nominal or perturbed), the context
//!   and reward per step, optionally with the policy GRU's hidden state replaced at given steps
//!   ([`Disturbance`]) and the steps until `y` is back in its pre-disturbance band
//!   ([`recovery_steps`]); [`deployment_episodes`] and [`mean_trace`]: several episodes and
//!   their per-step mean.
//!
//! Two readings ([`Mode`]), because the appendix leaves the conditions open:
//!
//! | | [`Mode::Fresh`] (default) | [`Mode::Reference`] (the official code's `vis`) |
//! |---|---|---|
//! | rollout start context | zero hidden state and previous action ([`fresh_starts`]) | the dataset step's stored hidden state and previous action ([`dataset_starts`]) |
//! | acting in the models | sampled | deterministic `tanh(μ)` |
//! | model step | a Gaussian sample of the member | the member's mean ([`ModelSampling::Mean`]) |
//! | episodes per deployment curve | 1 | 20, averaged per step over the live ones |
//! | disturbance | zeros, before the action of steps 200, 400, 600 | every unit −4 and the previous action 0, after the action of steps 200, 400, 600 (before 201, 401, 601) |
//!
//! Both run the model rollouts under the termination rule they are given (`maple context`: the
//! run's own) and clip states to the data's bounds. [`Mode::Fresh`] stays the default: from a zero state any difference between the
//! members' contexts is gathered inside the rollout, under the noise of training's acting and
//! model sampling, which is the appendix's claim ("different dynamics models are
//! distinguished by z"); and the shipped `vis` cannot have made the appendix's numbers as it
//! stands — it plots mean |z| of a tanh context (at most 1, where the appendix reports ranges
//! of 4.0–7.6), feeds back `predict(…)[…, :-1]` (the reward and the first S − 1 state deltas,
//! not `s + Δs`) and never terminates (a row beyond ±50 in some dimension is replaced by the
//! data's state). [`Mode::Reference`] takes its settings where they are meaningful;
//! docs/ALGORITHM.md lists each with its source.
//!
//! The statistic: the appendix writes `y_i = |z|_i / Dim(Z)` and reports ranges of
//! [6.9, 7.6] (HalfCheetah) and [4.0, 4.2] (Walker2d), which a tanh-bounded 16-d `z` cannot give
//! divided by 16 (at most 1). The default [`Statistic::L1`] is `Σ_i |z_i|` (in `[0, Dim(Z)]`,
//! where such ranges fit); [`Statistic::MeanAbs`] is the literal `Σ_i |z_i| / Dim(Z)` (what the
//! official `vis` code plots). Separability uses the whole vector `z`, not `y`.

use maple_data::PoolError;
use maple_env::EnvError;
use serde::{Deserialize, Serialize};

use crate::rollout::{ModelSampling, RolloutError};

/// What can go wrong in the context experiments.
#[derive(Debug, thiserror::Error)]
pub enum ContextError {
    /// A setting cannot work.
    #[error("invalid context setting {field} = {value}: {why}")]
    Setting {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: String,
        /// Why not.
        why: &'static str,
    },
    /// The model rollout failed.
    #[error(transparent)]
    Rollout(#[from] RolloutError),
    /// The environment failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The dataset's env pool could not be built.
    #[error(transparent)]
    Pool(#[from] PoolError),
}

/// Episodes per deployment curve in [`Mode::Reference`] (the official `vis` loop).
pub const REFERENCE_EPISODES: usize = 20;
/// The value [`Mode::Reference`] sets every hidden unit to at a disturbance (official `vis`:
/// a zero state minus 4).
pub const REFERENCE_DISTURB_VALUE: f32 = -4.0;
/// Appendix F.5's disturbance steps.
pub const DISTURB_STEPS: [usize; 3] = [200, 400, 600];

/// Which reading of Appendix F.5 (see the module docs for each setting and why
/// [`Mode::Fresh`] is the default).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Rollouts from a zero context, acting and the model sampled; one episode per curve;
    /// disturbances zero the state.
    #[default]
    Fresh,
    /// The official code's `vis`: rollouts from the stored context, deterministic acting, each
    /// member's mean; 20 episodes per curve; disturbances set the state to −4.
    Reference,
}

impl Mode {
    /// Its name in files.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Fresh => "fresh",
            Mode::Reference => "reference",
        }
    }

    /// Whether the policy acts deterministically in the model experiment.
    pub fn deterministic(self) -> bool {
        self == Mode::Reference
    }

    /// What the model experiment reads off each member.
    pub fn sampling(self) -> ModelSampling {
        match self {
            Mode::Fresh => ModelSampling::Sample,
            Mode::Reference => ModelSampling::Mean,
        }
    }

    /// Deployment episodes per curve.
    pub fn episodes(self) -> usize {
        match self {
            Mode::Fresh => 1,
            Mode::Reference => REFERENCE_EPISODES,
        }
    }

    /// The disturbances: [`DISTURB_STEPS`] before their action (fresh), or after it — before
    /// the next one, with the previous action zeroed too — as the official loop replaces
    /// the state once step `t`'s action is taken.
    pub fn disturbance(self) -> Disturbance {
        match self {
            Mode::Fresh => Disturbance { at: DISTURB_STEPS.to_vec(), ..Disturbance::default() },
            Mode::Reference => Disturbance {
                at: DISTURB_STEPS.iter().map(|t| t + 1).collect(),
                kind: DisturbKind::Constant(REFERENCE_DISTURB_VALUE),
                zero_last_action: true,
            },
        }
    }
}

/// The scalar read off a context vector `z` per step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Statistic {
    /// `Σ_i |z_i|` (the default; see the module docs for why).
    #[default]
    L1,
    /// `Σ_i |z_i| / Dim(Z)`: the appendix's formula read literally.
    MeanAbs,
}

impl Statistic {
    /// `y` of one context vector.
    pub fn of(self, z: &[f32]) -> f64 {
        let l1: f64 = z.iter().map(|v| f64::from(v.abs())).sum();
        match self {
            Statistic::L1 => l1,
            Statistic::MeanAbs => l1 / z.len().max(1) as f64,
        }
    }

    /// Its name in files and flags.
    pub fn name(self) -> &'static str {
        match self {
            Statistic::L1 => "l1",
            Statistic::MeanAbs => "mean-abs",
        }
    }
}

mod deployment;
mod model;

pub use deployment::*;
pub use model::*;

#[cfg(test)]
mod tests;
