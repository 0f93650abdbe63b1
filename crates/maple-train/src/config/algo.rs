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
    /// TD3+BC (Fujimoto & Gu 2021): TD3 with a normalised behaviour-cloning term, model-free.
    #[serde(rename = "td3bc")]
    Td3Bc,
    /// IQL (Kostrikov et al. 2022): expectile value regression and advantage-weighted policy
    /// extraction, model-free.
    Iql,
    /// CQL(H) (Kumar et al. 2020): SAC with the conservative importance-sampled logsumexp term,
    /// model-free.
    Cql,
    /// COMBO (Yu et al. 2021): CQL's term on the mixture of real rows and rollouts of the
    /// fitted ensemble.
    Combo,
    /// MOBILE (Sun et al. 2023): SAC on rollouts of the fitted ensemble with the
    /// model-Bellman-inconsistency penalty.
    Mobile,
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Algo {
    /// All eleven: MAPLE, its ablations and baselines of the paper, then the comparison suite.
    pub const ALL: [Algo; 11] = [
        Algo::Maple,
        Algo::Mopo,
        Algo::MopoLoose,
        Algo::SacOffline,
        Algo::VaribadMaple,
        Algo::Varibad,
        Algo::Td3Bc,
        Algo::Iql,
        Algo::Cql,
        Algo::Combo,
        Algo::Mobile,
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
            Algo::Td3Bc => "td3bc",
            Algo::Iql => "iql",
            Algo::Cql => "cql",
            Algo::Combo => "combo",
            Algo::Mobile => "mobile",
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
            Algo::Td3Bc => {
                "TD3+BC: TD3 plus the normalised behaviour-cloning term (α = 2.5), no model"
            }
            Algo::Iql => {
                "IQL: expectile value regression (τ = 0.7) and advantage-weighted policy \
                 extraction (β = 3), no model"
            }
            Algo::Cql => {
                "CQL(H): SAC with the conservative logsumexp term over random and policy actions \
                 (α = 5), no model"
            }
            Algo::Combo => {
                "COMBO: CQL's term pushed down on model-rollout states of MAPLE's ensemble, real \
                 ratio 0.5, per-task H and β"
            }
            Algo::Mobile => {
                "MOBILE: SAC on rollouts of MAPLE's ensemble, rewards penalised by the std of \
                 the members' Bellman estimates (per-task H and β)"
            }
        }
    }

    /// The algorithm of a name (`maple`, `mopo`, `mopo-loose`, `sac-offline`, `varibad-maple`,
    /// `varibad`, `td3bc`, `iql`, `cql`, `combo`, `mobile`).
    pub fn from_name(name: &str) -> Option<Algo> {
        Algo::ALL.into_iter().find(|a| a.name() == name)
    }

    /// Whether its agent is MAPLE's context-aware SAC (`maple_agents::ContextSac`, with the
    /// auxiliary task for the VariBAD pair); the others' policies are memoryless
    /// ([`Algo::agent`]).
    pub fn context_agent(self) -> bool {
        self.agent() == AgentKind::Context
    }

    /// The agent the algorithm trains.
    pub fn agent(self) -> AgentKind {
        match self {
            Algo::Maple | Algo::VaribadMaple | Algo::Varibad => AgentKind::Context,
            Algo::Mopo
            | Algo::MopoLoose
            | Algo::SacOffline
            | Algo::Cql
            | Algo::Combo
            | Algo::Mobile => AgentKind::Sac,
            Algo::Td3Bc => AgentKind::Td3Bc,
            Algo::Iql => AgentKind::Iql,
        }
    }

    /// Whether it trains VariBAD's auxiliary task (`varibad-maple`, `varibad`).
    pub fn varibad(self) -> bool {
        matches!(self, Algo::VaribadMaple | Algo::Varibad)
    }

    /// Whether the algorithm rolls out a dynamics ensemble.
    pub fn uses_model(self) -> bool {
        !matches!(self, Algo::SacOffline | Algo::Td3Bc | Algo::Iql | Algo::Cql)
    }

    /// Whether its per-task settings depend on the dataset kind everywhere (MOPO's, COMBO's and
    /// MOBILE's tables), so the kind must be known.
    pub fn needs_kind(self) -> bool {
        matches!(self, Algo::Mopo | Algo::Combo | Algo::Mobile)
    }
}

/// The agents the algorithms train.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AgentKind {
    /// MAPLE's context-aware SAC ([`maple_agents::ContextSac`]).
    Context,
    /// Plain SAC, with CQL's term or MOBILE's options where set ([`maple_agents::sac::Sac`]).
    Sac,
    /// TD3+BC ([`maple_agents::td3bc::Td3Bc`]).
    Td3Bc,
    /// IQL ([`maple_agents::iql::Iql`]).
    Iql,
}
