//! The resolved configuration a run directory records (`config.toml`).

use maple_dynamics::DynamicsConfig;
use maple_env::Task;
use serde::{Deserialize, Serialize};

use crate::config::{Algo, DatasetKind, RunConfig};
use crate::env::EnvConfig;
use crate::rollout::{RolloutBounds, RolloutConfig};

/// The agent's settings as resolved for the run (the context-aware SAC for `maple`, plain SAC
/// for the others).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum AgentConfig {
    /// MAPLE's agent.
    Context(maple_agents::context_sac::ContextSacConfig),
    /// Plain SAC (with CQL's term or MOBILE's target where set).
    Plain(maple_agents::sac::SacConfig),
    /// TD3+BC.
    Td3Bc(maple_agents::td3bc::Td3BcConfig),
    /// IQL.
    Iql(maple_agents::iql::IqlConfig),
}

/// What `config.toml` holds: everything the run was started with, resolved. `algo`, `task`,
/// `dataset` and `env` are top-level keys; `[settings]` holds the [`RunConfig`] (written
/// `[maple]` before the config was split into parts; both names read).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResolvedConfig {
    /// The algorithm.
    pub algo: Algo,
    /// The task.
    pub task: Task,
    /// Where the data came from (as given by the caller, e.g. a canonical path).
    pub dataset: String,
    /// The dataset kind that picked MOPO's per-task row (`mopo` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mopo_kind: Option<DatasetKind>,
    /// The run's settings.
    #[serde(alias = "maple")]
    pub settings: RunConfig,
    /// The rollout settings (`None` for `sac-offline`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rollout: Option<RolloutConfig>,
    /// The agent's settings.
    pub agent: AgentConfig,
    /// The data-derived clip ranges (MOPO: unbounded states).
    pub bounds: RolloutBounds,
    /// The evaluation environment (written as before the probe existed for MuJoCo tasks).
    pub env: EnvConfig,
    /// The dynamics ensemble's fit settings, recorded by the caller so a resume refits or
    /// reloads the same ensemble (`None`: not recorded / no model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<DynamicsConfig>,
}

#[cfg(test)]
mod tests;
