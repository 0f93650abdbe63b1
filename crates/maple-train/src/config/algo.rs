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
    /// VariBAD-MAPLE (Appendix F.6): MAPLE plus the auxiliary reconstruction of `(Δs, r)` and
    /// the KL of each context's Gaussian posterior to `N(0, I)`
    /// ([`maple_agents::context_sac::vae`]).
    VaribadMaple,
    /// VariBAD in the learned models (Table 2's column): VariBAD-MAPLE's learner without
    /// MAPLE's penalty (λ = 0) and truncated horizon (`H` = [`crate::config::VARIBAD_HORIZON`],
    /// back-propagated in windows of [`crate::config::VARIBAD_BPTT_WINDOW`]).
    Varibad,
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Algo {
    /// All six.
    pub const ALL: [Algo; 6] = [
        Algo::Maple,
        Algo::Mopo,
        Algo::MopoLoose,
        Algo::SacOffline,
        Algo::VaribadMaple,
        Algo::Varibad,
    ];

    /// The name in `config.toml` and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Maple => "maple",
            Algo::Mopo => "mopo",
            Algo::MopoLoose => "mopo-loose",
            Algo::SacOffline => "sac-offline",
            Algo::VaribadMaple => "varibad-maple",
            Algo::Varibad => "varibad",
        }
    }

    /// One line on what it trains (`maple train --help`).
    pub fn summary(self) -> &'static str {
        match self {
            Algo::Maple => "MAPLE: context-aware SAC on penalised model rollouts",
            Algo::Mopo => {
                "MOPO: plain SAC on penalised rollouts with MOPO's own per-task H and λ, no \
                 clips, 7 members"
            }
            Algo::MopoLoose => {
                "MOPO with MAPLE's constraints (H = 10, λ = 0.25, the penalty clip, 20 members)"
            }
            Algo::SacOffline => "plain SAC on the real data only (no model, no rollouts)",
            Algo::VaribadMaple => {
                "VariBAD-MAPLE (App. F.6): MAPLE plus the reconstruction of (Δs, r) from each \
                 context's Gaussian posterior sample and its KL to N(0, I)"
            }
            Algo::Varibad => {
                "VariBAD in the learned models: VariBAD-MAPLE's learner without MAPLE's penalty \
                 (λ = 0) and truncation (whole 1000-step rollouts, back-propagated in windows \
                 of 50), its encoder reading (s, a, r)"
            }
        }
    }

    /// The algorithm of a name (`maple`, `mopo`, `mopo-loose`, `sac-offline`, `varibad-maple`,
    /// `varibad`).
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::ALL.into_iter().find(|a| a.name() == name)
    }

    /// Whether its agent is MAPLE's context-aware SAC (`maple_agents::ContextSac`, with the
    /// auxiliary task for the VariBAD pair); the others train plain SAC
    /// (`maple_agents::sac::Sac`).
    pub fn context_agent(self) -> bool {
        matches!(self, Algo::Maple | Algo::VaribadMaple | Algo::Varibad)
    }

    /// Whether it trains VariBAD's auxiliary task (`varibad-maple`, `varibad`).
    pub fn varibad(self) -> bool {
        matches!(self, Algo::VaribadMaple | Algo::Varibad)
    }

    /// Whether the algorithm rolls out a dynamics ensemble.
    pub fn uses_model(self) -> bool {
        self != Algo::SacOffline
    }
}
