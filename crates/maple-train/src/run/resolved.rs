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
    /// Plain SAC.
    Plain(maple_agents::sac::SacConfig),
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
mod tests {
    use super::*;
    use crate::config::mopo_config;

    fn bounds() -> RolloutBounds {
        let b = RolloutBounds::unbounded(11, -1.0, 3.0);
        RolloutBounds { state_min: vec![-100.0; 11], state_max: vec![100.0; 11], ..b }
    }

    #[test]
    fn resolved_configs_round_trip_through_toml() {
        let task = Task::Hopper;
        let cfg = RunConfig::official().reduced();
        let r = ResolvedConfig {
            algo: Algo::Maple,
            task,
            dataset: "x.hdf5".into(),
            mopo_kind: None,
            rollout: Some(cfg.rollout_config(task)),
            agent: AgentConfig::Context(crate::algos::maple::agent_config(&cfg, task, &bounds())),
            settings: cfg.clone(),
            bounds: bounds(),
            env: EnvConfig::mujoco(task),
            dynamics: Some(DynamicsConfig::default()),
        };
        let text = toml::to_string(&r).unwrap();
        assert!(text.starts_with("algo = \"maple\"\ntask = \"hopper\"\n"), "{text}");
        let back: ResolvedConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, r);
        // Q-target clip: [(−1 − 20·0.25)/0.01, 3/0.01].
        let AgentConfig::Context(a) = &r.agent else { unreachable!() };
        let (lo, hi) = a.q_target_bounds.unwrap();
        assert!((lo + 600.0).abs() < 1e-2 && (hi - 300.0).abs() < 1e-2, "{lo} {hi}");
        // MOPO (no clip: f32::MAX survives TOML) and offline SAC (no rollout section).
        let m = mopo_config(&cfg, task, DatasetKind::Medium);
        let r = ResolvedConfig {
            algo: Algo::Mopo,
            mopo_kind: Some(DatasetKind::Medium),
            rollout: Some(m.rollout_config(task)),
            agent: AgentConfig::Plain(crate::algos::sac::agent_config(&m, task)),
            settings: m,
            ..r
        };
        let text = toml::to_string(&r).unwrap();
        assert!(text.contains("algo = \"mopo\"") && text.contains("mopo_kind = \"medium\""));
        assert_eq!(toml::from_str::<ResolvedConfig>(&text).unwrap(), r);
        let r = ResolvedConfig { algo: Algo::SacOffline, rollout: None, mopo_kind: None, ..r };
        let text = toml::to_string(&r).unwrap();
        assert!(!text.contains("[rollout]"), "{text}");
        assert_eq!(toml::from_str::<ResolvedConfig>(&text).unwrap(), r);
        // A config.toml written before the config's split into parts (table `[maple]`) reads
        // equal.
        let old = text.replace("[settings", "[maple");
        assert!(old.contains("[maple]"), "{old}");
        assert_eq!(toml::from_str::<ResolvedConfig>(&old).unwrap(), r);
    }
}
