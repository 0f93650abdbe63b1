//! The evaluation environment of a run: which one ([`EnvConfig`], recorded as `config.toml`'s
//! `[env]`) and the batch of environments the evaluation steps ([`EvalEnvs`]).
//!
//! Two kinds, behind one trait:
//! - [`EnvConfig::Mujoco`]: the real locomotion task, simulated by MuJoCo — [`VecEnv`] with
//!   the feature `mujoco` (on by default); without it, building one is
//!   [`EnvBuildError::NoMujoco`] (a configuration naming it still reads and writes);
//! - [`EnvConfig::Drift`]: the [`Drift`] probe of a task's shape, stepped in order by
//!   [`SerialEnvs`] — no simulator, so the run driver and its conformance harness build and run
//!   without libmujoco.
//!
//! `[env]` is written untagged: a MuJoCo table is exactly the [`MujocoConfig`] (as before this
//! enum existed, so older run directories read), a probe table has `obs_dim` and `act_dim`.

use maple_core::Rng;
#[cfg(feature = "mujoco")]
use maple_env::mujoco::VecEnv;
use maple_env::probe::{Drift, DriftConfig};
use maple_env::{Action, Env, EnvError, MujocoConfig, Perturbation, StepResult, Task};
use serde::{Deserialize, Serialize};

/// Which environment a run is evaluated in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum EnvConfig {
    /// A MuJoCo locomotion task.
    Mujoco(MujocoConfig),
    /// The linear [`Drift`] probe (no simulator).
    Drift(DriftConfig),
}

/// Why the evaluation environments could not be built.
#[derive(Debug, thiserror::Error)]
pub enum EnvBuildError {
    /// A MuJoCo task was asked of a build without the `mujoco` feature.
    #[error(
        "the evaluation environment is MuJoCo's {task} but this build has no MuJoCo (feature \
         `mujoco` of maple-train is off); rebuild with it, or train with eval_episodes = 0"
    )]
    NoMujoco {
        /// The task asked for.
        task: &'static str,
    },
    /// MuJoCo could not build the task (missing assets, bad perturbation).
    #[cfg(feature = "mujoco")]
    #[error(transparent)]
    Mujoco(#[from] maple_env::mujoco::MujocoError),
    /// The probe's configuration is out of range.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A perturbation was asked of an environment without a physical model.
    #[error("perturbation {0:?} needs a MuJoCo environment; the probe has no physics to scale")]
    Perturbation(Perturbation),
}

impl From<MujocoConfig> for EnvConfig {
    fn from(c: MujocoConfig) -> Self {
        EnvConfig::Mujoco(c)
    }
}

impl From<DriftConfig> for EnvConfig {
    fn from(c: DriftConfig) -> Self {
        EnvConfig::Drift(c)
    }
}

impl EnvConfig {
    /// The MuJoCo task `task` with its defaults (v4, 1000 steps, unperturbed).
    pub fn mujoco(task: Task) -> Self {
        EnvConfig::Mujoco(MujocoConfig::new(task))
    }

    /// The [`Drift`] probe of `task`'s observation and action widths.
    pub fn drift_like(task: Task) -> Self {
        EnvConfig::Drift(DriftConfig::new(task.obs_dim(), task.act_dim()))
    }

    /// `(S, A)` of its observations and actions.
    pub fn dims(&self) -> (usize, usize) {
        match self {
            EnvConfig::Mujoco(c) => (c.task.obs_dim(), c.task.act_dim()),
            EnvConfig::Drift(c) => (c.obs_dim, c.act_dim),
        }
    }

    /// A name for messages: the task's (`hopper`) or `drift(S, A)`.
    pub fn label(&self) -> String {
        match self {
            EnvConfig::Mujoco(c) => c.task.name().to_string(),
            EnvConfig::Drift(c) => format!("drift({}, {})", c.obs_dim, c.act_dim),
        }
    }

    /// The MuJoCo task, if it is one.
    pub fn task(&self) -> Option<Task> {
        match self {
            EnvConfig::Mujoco(c) => Some(c.task),
            EnvConfig::Drift(_) => None,
        }
    }

    /// The same environment with episodes cut after at most `steps` steps.
    pub fn capped(&self, steps: usize) -> Self {
        let mut e = self.clone();
        match &mut e {
            EnvConfig::Mujoco(c) => c.max_episode_steps = c.max_episode_steps.min(steps),
            EnvConfig::Drift(c) => c.max_episode_steps = c.max_episode_steps.min(steps),
        }
        e
    }

    /// The same environment with its perturbation replaced by `p` (refused for a probe unless
    /// `p` is the identity).
    pub fn perturbed(&self, p: Perturbation) -> Result<Self, EnvBuildError> {
        match self {
            EnvConfig::Mujoco(c) => {
                Ok(EnvConfig::Mujoco(MujocoConfig { perturbation: p, ..c.clone() }))
            }
            EnvConfig::Drift(_) if p.is_identity() => Ok(self.clone()),
            EnvConfig::Drift(_) => Err(EnvBuildError::Perturbation(p)),
        }
    }

    /// `n` environments of this configuration.
    pub fn build(&self, n: usize) -> Result<Box<dyn EvalEnvs>, EnvBuildError> {
        match self {
            #[cfg(feature = "mujoco")]
            EnvConfig::Mujoco(c) => Ok(Box::new(VecEnv::new(c, n)?)),
            #[cfg(not(feature = "mujoco"))]
            EnvConfig::Mujoco(c) => Err(EnvBuildError::NoMujoco { task: c.task.name() }),
            EnvConfig::Drift(c) => {
                let envs = (0..n).map(|_| Drift::new(c.clone())).collect::<Result<_, _>>()?;
                Ok(Box::new(SerialEnvs::new(envs, self.label())))
            }
        }
    }
}

/// A batch of episodic environments of one shape, as the evaluation steps them: reset one,
/// step a subset with one action row each.
pub trait EvalEnvs {
    /// Number of environments.
    fn len(&self) -> usize;
    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// `(S, A)` of their observations and actions.
    fn dims(&self) -> (usize, usize);
    /// A name for messages (the task's, or the probe's).
    fn label(&self) -> String;
    /// Starts a new episode in environment `i` and returns its first observation.
    fn reset(&mut self, i: usize, rng: &mut Rng) -> Vec<f32>;
    /// Steps environment `which[k]` with `actions[k·A..(k+1)·A]` for every `k`; results in
    /// `which` order, identical whatever the thread count.
    fn step_some(&mut self, which: &[usize], actions: &[f32]) -> Result<Vec<StepResult>, EnvError>;
}

#[cfg(feature = "mujoco")]
impl EvalEnvs for VecEnv {
    fn len(&self) -> usize {
        VecEnv::len(self)
    }

    fn dims(&self) -> (usize, usize) {
        let t = self.task();
        (t.obs_dim(), t.act_dim())
    }

    fn label(&self) -> String {
        self.task().name().to_string()
    }

    fn reset(&mut self, i: usize, rng: &mut Rng) -> Vec<f32> {
        self.envs_mut()[i].reset(rng)
    }

    fn step_some(&mut self, which: &[usize], actions: &[f32]) -> Result<Vec<StepResult>, EnvError> {
        Ok(VecEnv::step_some(self, which, actions))
    }
}

/// Any [`Env`]s stepped one after another through [`Env::step`] (for cheap environments such
/// as the probes, where threads would cost more than they save).
#[derive(Debug)]
pub struct SerialEnvs<E> {
    envs: Vec<E>,
    dims: (usize, usize),
    label: String,
}

impl<E: Env> SerialEnvs<E> {
    /// Wraps `envs` (all of one shape; the first one's spaces give the dims), named `label` in
    /// messages.
    pub fn new(envs: Vec<E>, label: String) -> Self {
        let dims =
            envs.first().map_or((0, 0), |e| (e.observation_space().dim(), e.action_space().dim()));
        SerialEnvs { envs, dims, label }
    }
}

impl<E: Env> EvalEnvs for SerialEnvs<E> {
    fn len(&self) -> usize {
        self.envs.len()
    }

    fn dims(&self) -> (usize, usize) {
        self.dims
    }

    fn label(&self) -> String {
        self.label.clone()
    }

    fn reset(&mut self, i: usize, rng: &mut Rng) -> Vec<f32> {
        self.envs[i].reset(rng)
    }

    fn step_some(&mut self, which: &[usize], actions: &[f32]) -> Result<Vec<StepResult>, EnvError> {
        let a = self.dims.1;
        if actions.len() != which.len() * a {
            return Err(EnvError::InvalidAction {
                action: format!("{} values for {} environments", actions.len(), which.len()),
                space: format!("{} rows of Box({a})", which.len()),
            });
        }
        which
            .iter()
            .enumerate()
            .map(|(k, &i)| self.envs[i].step(Action::Continuous(&actions[k * a..(k + 1) * a])))
            .collect()
    }
}

#[cfg(test)]
mod tests;
