//! The offline algorithms by name.

use serde::{Deserialize, Serialize};

/// The offline algorithms the driver runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// MAPLE: context-aware SAC on penalised model rollouts.
    Maple,
    /// MOPO with its own per-task constants ([`crate::config::mopo_config`]).
    Mopo,
    /// MOPO with MAPLE's constraints (`H`, λ, clip, ensemble of the MAPLE config).
    MopoLoose,
    /// Plain SAC on the real data only.
    SacOffline,
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Algo {
    /// All four.
    pub const ALL: [Algo; 4] = [Algo::Maple, Algo::Mopo, Algo::MopoLoose, Algo::SacOffline];

    /// The name in `config.toml` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Maple => "maple",
            Algo::Mopo => "mopo",
            Algo::MopoLoose => "mopo-loose",
            Algo::SacOffline => "sac-offline",
        }
    }

    /// The algorithm of a name (`maple`, `mopo`, `mopo-loose`, `sac-offline`).
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::ALL.into_iter().find(|a| a.name() == name)
    }

    /// Whether its agent is MAPLE's context-aware SAC (`maple_agents::ContextSac`); the others
    /// train plain SAC (`maple_agents::sac::Sac`).
    pub fn context_agent(self) -> bool {
        self == Algo::Maple
    }

    /// Whether the algorithm rolls out a dynamics ensemble.
    pub fn uses_model(self) -> bool {
        self != Algo::SacOffline
    }
}
