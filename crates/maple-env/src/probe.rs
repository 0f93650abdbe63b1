//! Probe environments: tiny continuous-control MDPs with known value functions, the standard
//! "RL debugging" probes (A. Jones, *Debugging RL, Without the Agonizing Pain*). Each isolates
//! one part of an agent: value regression, observation dependence, bootstrapping with
//! discounting, and action dependence. Observations are `[1]`, actions `[1]` in `[−1, 1]`.
//!
//! | [`ProbeKind`] | episode | analytic Q |
//! |---|---|---|
//! | `ConstantReward` | obs 0, one step, r = 1 | Q = 1 |
//! | `ObservationReward` | obs ±1 (random), one step, r = obs | Q(s, ·) = s |
//! | `TwoStepDiscount` | obs 0 → obs 1, r = 0 then 1 | Q(0, ·) = γ, Q(1, ·) = 1 |
//! | `ActionReward` | obs 0, one step, r = a | Q(0, a) = a, best a = 1 |
//!
//! [`Drift`] is of another kind: a deterministic linear MDP of any observation and action
//! width (a locomotion task's shape, e.g. Hopper's 11 and 3) in which the run driver, the
//! evaluation and the whole offline pipeline can be exercised without a simulator.
//!
//! ```
//! use maple_core::Rng;
//! use maple_env::probe::{Probe, ProbeKind};
//! use maple_env::{Action, Env};
//! let mut env = Probe::new(ProbeKind::TwoStepDiscount);
//! let mut rng = Rng::new(0);
//! assert_eq!(env.reset(&mut rng), vec![0.0]);
//! let s = env.step(Action::Continuous(&[0.3])).unwrap();
//! assert_eq!((s.obs[0], s.reward, s.terminated), (1.0, 0.0, false));
//! let s = env.step(Action::Continuous(&[0.3])).unwrap();
//! assert_eq!((s.reward, s.terminated), (1.0, true));
//! ```

use maple_core::Rng;

use crate::{Action, Env, EnvError, Space, StepResult};

/// The height-like first coordinate's resting value in [`Drift`].
pub const DRIFT_POSTURE: f32 = 1.25;
/// [`Drift`] terminates when the first coordinate falls below this (a fallen hopper).
pub const DRIFT_FALL: f32 = 0.7;

/// Which probe.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ProbeKind {
    /// One observation, one step, reward 1.
    ConstantReward,
    /// Observation ±1 at random, one step, reward = observation.
    ObservationReward,
    /// Two steps: reward 0 then 1; tests bootstrapping and γ.
    TwoStepDiscount,
    /// One step, reward = the action (in [−1, 1]).
    ActionReward,
}

impl ProbeKind {
    /// All probes.
    pub const ALL: [ProbeKind; 4] = [
        ProbeKind::ConstantReward,
        ProbeKind::ObservationReward,
        ProbeKind::TwoStepDiscount,
        ProbeKind::ActionReward,
    ];
}

/// A probe environment.
#[derive(Clone, Debug)]
pub struct Probe {
    kind: ProbeKind,
    obs: f32,
    t: usize,
    live: bool,
}

impl Probe {
    /// A probe of this kind (call [`Env::reset`] first).
    pub fn new(kind: ProbeKind) -> Self {
        Probe { kind, obs: 0.0, t: 0, live: false }
    }

    /// Which probe.
    pub fn kind(&self) -> ProbeKind {
        self.kind
    }
}

impl Env for Probe {
    fn observation_space(&self) -> Space {
        Space::Box { low: vec![-1.0], high: vec![1.0] }
    }

    fn action_space(&self) -> Space {
        Space::Box { low: vec![-1.0], high: vec![1.0] }
    }

    fn reset(&mut self, rng: &mut Rng) -> Vec<f32> {
        self.obs = match self.kind {
            ProbeKind::ObservationReward => {
                if rng.below(2) == 0 {
                    -1.0
                } else {
                    1.0
                }
            }
            _ => 0.0,
        };
        self.t = 0;
        self.live = true;
        vec![self.obs]
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        let a = match action {
            Action::Continuous(&[a]) if a.is_finite() => a,
            _ => {
                return Err(EnvError::InvalidAction {
                    action: action.to_string(),
                    space: self.action_space().to_string(),
                });
            }
        };
        self.t += 1;
        let (obs, reward, terminated) = match self.kind {
            ProbeKind::ConstantReward => (0.0, 1.0, true),
            ProbeKind::ObservationReward => (0.0, f64::from(self.obs), true),
            ProbeKind::TwoStepDiscount => {
                if self.t == 1 {
                    (1.0, 0.0, false)
                } else {
                    (0.0, 1.0, true)
                }
            }
            ProbeKind::ActionReward => (0.0, f64::from(a.clamp(-1.0, 1.0)), true),
        };
        self.obs = obs;
        self.live = !terminated;
        Ok(StepResult { obs: vec![obs], reward, terminated, truncated: false })
    }
}

/// How to build a [`Drift`] probe.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DriftConfig {
    /// Observation width `S` (at least 1).
    pub obs_dim: usize,
    /// Action width `A` (at least 1).
    pub act_dim: usize,
    /// Steps after which an episode is truncated.
    pub max_episode_steps: usize,
}

impl DriftConfig {
    /// A probe of `S` observations and `A` actions with 1000-step episodes.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        DriftConfig { obs_dim, act_dim, max_episode_steps: 1000 }
    }
}

/// A locomotion-shaped linear probe. With posture `p = (1.25, 0, …, 0)`:
/// - reset: `s₀ = p + 0.05·ε`, `ε ~ N(0, I)` (f32 normals from the episode's `Rng`);
/// - step: `s'ⱼ = pⱼ + 0.95·(sⱼ − pⱼ) + 0.05·a[j mod A]` with `a` clamped to `[−1, 1]`;
///   reward `1 + 0.1·s[5 mod S]` (of the state before the step);
/// - terminated when `s'₀ < 0.7` (only reachable by pushing `a₀` towards −1 for a while),
///   truncated after `max_episode_steps`.
///
/// ```
/// use maple_core::Rng;
/// use maple_env::probe::{Drift, DriftConfig};
/// use maple_env::{Action, Env};
/// let mut env = Drift::new(DriftConfig::new(11, 3)).unwrap();
/// let s0 = env.reset(&mut Rng::new(0));
/// let mut steps = 0;
/// loop {
///     steps += 1;
///     let r = env.step(Action::Continuous(&[-1.0, 0.0, 0.0])).unwrap();
///     if r.done() {
///         assert!(r.terminated && r.obs[0] < 0.7);
///         break;
///     }
/// }
/// assert!(s0[0] > 1.0 && steps > 10);
/// ```
#[derive(Clone, Debug)]
pub struct Drift {
    cfg: DriftConfig,
    state: Vec<f32>,
    steps: usize,
    live: bool,
}

impl Drift {
    /// A probe of `cfg`; refuses zero widths or a zero step limit.
    pub fn new(cfg: DriftConfig) -> Result<Self, EnvError> {
        if cfg.obs_dim == 0 || cfg.act_dim == 0 || cfg.max_episode_steps == 0 {
            return Err(EnvError::InvalidConfig {
                what: format!(
                    "drift probe with obs_dim {}, act_dim {}, max_episode_steps {}",
                    cfg.obs_dim, cfg.act_dim, cfg.max_episode_steps
                ),
                why: "all three must be positive",
            });
        }
        Ok(Drift { state: vec![0.0; cfg.obs_dim], cfg, steps: 0, live: false })
    }

    /// Its configuration.
    pub fn config(&self) -> &DriftConfig {
        &self.cfg
    }

    fn posture(j: usize) -> f32 {
        if j == 0 { DRIFT_POSTURE } else { 0.0 }
    }
}

impl Env for Drift {
    fn observation_space(&self) -> Space {
        let n = self.cfg.obs_dim;
        Space::Box { low: vec![f32::NEG_INFINITY; n], high: vec![f32::INFINITY; n] }
    }

    fn action_space(&self) -> Space {
        let n = self.cfg.act_dim;
        Space::Box { low: vec![-1.0; n], high: vec![1.0; n] }
    }

    fn reset(&mut self, rng: &mut Rng) -> Vec<f32> {
        for (j, s) in self.state.iter_mut().enumerate() {
            *s = Self::posture(j) + 0.05 * rng.normal();
        }
        self.steps = 0;
        self.live = true;
        self.state.clone()
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        let a = match action {
            Action::Continuous(a)
                if a.len() == self.cfg.act_dim && a.iter().all(|x| x.is_finite()) =>
            {
                a
            }
            _ => {
                return Err(EnvError::InvalidAction {
                    action: action.to_string(),
                    space: self.action_space().to_string(),
                });
            }
        };
        let (s_dim, a_dim) = (self.cfg.obs_dim, self.cfg.act_dim);
        let reward = 1.0 + 0.1 * f64::from(self.state[5 % s_dim]);
        for (j, s) in self.state.iter_mut().enumerate() {
            let p = Self::posture(j);
            *s = p + 0.95 * (*s - p) + 0.05 * a[j % a_dim].clamp(-1.0, 1.0);
        }
        self.steps += 1;
        let terminated = self.state[0] < DRIFT_FALL;
        let truncated = !terminated && self.steps >= self.cfg.max_episode_steps;
        self.live = !(terminated || truncated);
        Ok(StepResult { obs: self.state.clone(), reward, terminated, truncated })
    }
}

#[cfg(test)]
mod tests;
