//! `maple-env`: environments MAPLE is trained and evaluated in, behind one small [`Env`] trait.
//!
//! | piece | what |
//! |---|---|
//! | [`Env`], [`StepResult`], [`Space`], [`Action`] | the interface every environment implements |
//! | [`treasure`] | Treasure Explorer, the paper's Appendix B toy task (discrete actions) |
//! | [`mujoco`] (feature `mujoco`, on by default) | Hopper, HalfCheetah, Walker2d on MuJoCo 3.17.0, bitwise equal to Gymnasium 1.4.0 v4 / v5; perturbed dynamics; [`mujoco::VecEnv`] for parallel evaluation |
//! | [`Task`], [`Version`], [`MujocoConfig`], [`Perturbation`] | the locomotion tasks' fixed facts and how a simulated task is configured (plain data: no MuJoCo needed) |
//! | [`termination`] | termination functions for model rollouts (MOPO / MAPLE / polixir variants) |
//! | [`probe`] | probe environments with analytic values, for testing agents, and [`probe::Drift`], a locomotion-shaped linear MDP for testing the run driver without a simulator |
//!
//! The trait is deliberately general: discrete environments (the toy task) and continuous
//! ones (MuJoCo locomotion, added later) share it through the borrowed [`Action`] enum, and each
//! declares its [`Space`]s. Environments are Markov in their own state; any recurrent state
//! (a GRU's hidden vector, a context) lives in the policy, never in the environment.
//! `terminated` and `truncated` follow Gymnasium's meaning: `terminated` = the MDP reached a
//! terminal state (do not bootstrap), `truncated` = the episode was cut by an outside limit
//! (bootstrap from the final observation).
//!
//! ```
//! use maple_core::Rng;
//! use maple_env::treasure::{Dynamics, Move, TreasureConfig, TreasureExplorer};
//! use maple_env::{Action, Env};
//!
//! let mut env = TreasureExplorer::new(TreasureConfig::default(), Dynamics::Treasure.into());
//! let mut rng = Rng::new(0);
//! let _obs = env.reset(&mut rng);
//! let mut ret = 0.0;
//! loop {
//!     let s = env.step(Action::Discrete(Move::Up.index())).unwrap();
//!     ret += s.reward;
//!     if s.done() { break; }
//! }
//! assert_eq!(ret, 50.0); // five treasures
//! ```
#![deny(missing_docs)]

#[cfg(feature = "mujoco")]
pub mod mujoco;
mod mujoco_config;
pub mod probe;
mod task;
pub mod termination;
pub mod treasure;

pub use mujoco_config::{MujocoConfig, Perturbation};
pub use task::{Task, Version};

use maple_core::Rng;

/// What went wrong when stepping an environment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// The action does not belong to the action space.
    #[error("invalid action {action} for action space {space}")]
    InvalidAction {
        /// The action as given.
        action: String,
        /// The space it should have come from.
        space: String,
    },
    /// `step` was called before `reset` or after the episode ended.
    #[error("step called on an environment that needs a reset (episode over or never started)")]
    NeedsReset,
    /// An environment's configuration is out of range.
    #[error("invalid environment: {what}: {why}")]
    InvalidConfig {
        /// The configuration as given.
        what: String,
        /// What a valid one is.
        why: &'static str,
    },
}

/// An observation or action space.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Space {
    /// Integers `0..n`.
    Discrete(usize),
    /// A box of real vectors with per-dimension bounds (`low.len() == high.len()` = the
    /// dimension; infinite bounds allowed).
    Box {
        /// Lower bounds.
        low: Vec<f32>,
        /// Upper bounds.
        high: Vec<f32>,
    },
}

impl Space {
    /// The dimension of a vector in this space (1 for a discrete space's index).
    pub fn dim(&self) -> usize {
        match self {
            Space::Discrete(_) => 1,
            Space::Box { low, .. } => low.len(),
        }
    }

    /// Whether `action` belongs to this space.
    pub fn contains(&self, action: Action<'_>) -> bool {
        match (self, action) {
            (Space::Discrete(n), Action::Discrete(a)) => a < *n,
            (Space::Box { low, high }, Action::Continuous(a)) => {
                a.len() == low.len()
                    && a.iter().zip(low.iter().zip(high)).all(|(x, (l, h))| *x >= *l && *x <= *h)
            }
            _ => false,
        }
    }
}

impl std::fmt::Display for Space {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Space::Discrete(n) => write!(f, "Discrete({n})"),
            Space::Box { low, .. } => write!(f, "Box({})", low.len()),
        }
    }
}

/// An action, borrowed: a discrete index or a continuous vector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action<'a> {
    /// Index into a [`Space::Discrete`].
    Discrete(usize),
    /// A vector in a [`Space::Box`].
    Continuous(&'a [f32]),
}

impl std::fmt::Display for Action<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Action::Discrete(a) => write!(f, "{a}"),
            Action::Continuous(a) => write!(f, "{a:?}"),
        }
    }
}

/// The outcome of one [`Env::step`].
#[derive(Clone, Debug, PartialEq)]
pub struct StepResult {
    /// The next observation, `[obs_dim]`.
    pub obs: Vec<f32>,
    /// The reward of this transition.
    pub reward: f64,
    /// The MDP reached a terminal state: the value after it is zero.
    pub terminated: bool,
    /// The episode was cut by an outside limit: the value after it is not zero.
    pub truncated: bool,
}

impl StepResult {
    /// Whether the episode is over (terminated or truncated).
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// An episodic environment.
pub trait Env {
    /// The space observations live in.
    fn observation_space(&self) -> Space;
    /// The space actions must come from.
    fn action_space(&self) -> Space;
    /// Starts a new episode, drawing anything random (initial state, the deployed dynamics)
    /// from `rng`, and returns the first observation `[obs_dim]`.
    fn reset(&mut self, rng: &mut Rng) -> Vec<f32>;
    /// Applies `action`. Errors on an action outside [`Env::action_space`] or when the episode
    /// is over.
    fn step(&mut self, action: Action<'_>) -> Result<StepResult, EnvError>;
}
