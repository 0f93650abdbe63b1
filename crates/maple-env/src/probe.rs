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
