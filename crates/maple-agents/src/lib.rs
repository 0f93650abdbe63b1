//! `maple-agents`: the learning agents — their networks, acting, and update rules.
//!
//! | piece | what |
//! |---|---|
//! | [`ppo`] | PPO: [`ppo::gae`], the clipped surrogate, the clipped value loss, the entropy bonus, minibatch epochs over whole episodes ([`ppo::update`]) |
//! | [`sac`] | SAC: twin critics with Polyak targets, automatic entropy tuning, tanh-Gaussian actor ([`sac::Sac`]), replay buffer, checkpoints and training states |
//! | [`context_sac`] | MAPLE's context-aware SAC: GRU context extractors, twin critics and a tanh-Gaussian actor on `H`-step windows ([`ContextSac`]) |
//! | [`sac_core`] | the SAC math both share: Bellman target with optional clip, twin-critic min and the actor's gradient routing, the α step, Polyak, [`sac_core::UpdateOrder`] |
//! | [`td3bc`] | TD3+BC: TD3 with target policy smoothing, delayed actor updates and a behaviour-cloning term weighted by `λ = α / mean\|Q\|` ([`td3bc::Td3Bc`]) |
//! | [`iql`] | IQL: expectile value regression, twin critics on `r + γ(1 − d)V(s′)`, advantage-weighted Gaussian actor with a cosine-decayed rate ([`iql::Iql`]) |
//! | [`normalize`] | the offline baselines' observation normaliser `(s − μ)/σ` ([`normalize::ObsNormalizer`]) |
//! | [`MemorylessPolicy`] | what evaluation and export need of a policy without recurrent state (SAC, CQL, COMBO, MOBILE, TD3+BC, IQL) |
//! | [`ActorCritic`] | a categorical actor and a value critic, either MLPs ([`Arch::Mlp`], the *conservative* policy of Appendix B) or GRU context extractors feeding MLPs ([`Arch::Gru`], the *adaptable* policy) |
//!
//! Policies keep no hidden state of their own: the recurrent state is an explicit
//! [`RecurrentState`] the caller owns, reset per episode. Every random draw takes an explicit
//! [`maple_core::Rng`].
//!
//! ```
//! use maple_agents::{ActScratch, ActorCritic, ActorCriticConfig, Arch};
//! use maple_core::Rng;
//!
//! let cfg = ActorCriticConfig { arch: Arch::Gru { hidden: 8 }, ..ActorCriticConfig::new(3, 2) };
//! let mut rng = Rng::new(0);
//! let ac = ActorCritic::new(cfg, &mut rng).unwrap();
//! let mut state = ac.initial_state(4);
//! let mut scratch = ac.act_scratch(4);
//! let obs = vec![0.5f32; 4 * 3];
//! ac.act(&obs, 4, &mut state, &mut scratch);
//! let a = scratch.head.sample(0, &mut rng);
//! assert!(a < 2);
//! assert_eq!(scratch.values().len(), 4);
//! ```
#![deny(missing_docs)]

pub mod context_sac;
mod error;
pub mod iql;
mod memoryless;
pub mod normalize;
mod policy;
pub mod ppo;
pub mod sac;
pub mod sac_core;
mod state;
pub mod td3bc;
mod twin;

pub use context_sac::{ContextSac, ContextSacConfig, ContextSacError, ContextSacMetrics};
pub use error::AgentError;
pub use memoryless::MemorylessPolicy;
pub use policy::{ActScratch, ActorCritic, ActorCriticConfig, Arch, RecurrentState, SeqWorkspace};
