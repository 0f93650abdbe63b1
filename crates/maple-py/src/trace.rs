//! Evaluation environments that record what the evaluation does: [`TracedEnvs`] wraps the
//! environments `maple_train::eval::evaluate` steps (MuJoCo's [`VecEnv`], or whatever
//! [`EnvConfig::build`] makes) and keeps, per episode, the start state (MuJoCo's qpos and
//! qvel after the reset), every observation, action and reward. The environments themselves
//! are untouched, so the evaluation's returns are the same with or without the record.

use maple_core::Rng;
use maple_env::mujoco::VecEnv;
use maple_env::{EnvError, StepResult};
use maple_train::env::{EnvBuildError, EnvConfig, EvalEnvs};

/// One evaluation episode as it happened.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeTrace {
    /// MuJoCo's generalised positions after the reset (empty for environments without them).
    pub qpos0: Vec<f64>,
    /// MuJoCo's generalised velocities after the reset (empty likewise).
    pub qvel0: Vec<f64>,
    /// `[T + 1, S]`: the reset's observation, then each step's.
    pub observations: Vec<f32>,
    /// `[T, A]`: the actions, as the environment received them.
    pub actions: Vec<f32>,
    /// `[T]`: the rewards.
    pub rewards: Vec<f64>,
    /// The last step terminated the episode.
    pub terminated: bool,
    /// The last step truncated it (the environment's time limit).
    pub truncated: bool,
}

/// The wrapped environments.
enum Inner {
    /// MuJoCo: its start states can be read.
    Mujoco(VecEnv),
    /// Any other kind (the drift probe).
    Other(Box<dyn EvalEnvs>),
}

/// Environments that record every episode ([`EpisodeTrace`], in the order the episodes
/// start, which is the evaluation's episode order).
pub struct TracedEnvs {
    inner: Inner,
    /// The episode each environment is running.
    slot: Vec<usize>,
    /// The episodes so far.
    pub episodes: Vec<EpisodeTrace>,
}

impl TracedEnvs {
    /// `n` environments of `env`, recorded.
    pub fn build(env: &EnvConfig, n: usize) -> Result<Self, EnvBuildError> {
        let inner = match env {
            EnvConfig::Mujoco(c) => Inner::Mujoco(VecEnv::new(c, n)?),
            other => Inner::Other(other.build(n)?),
        };
        Ok(TracedEnvs { inner, slot: vec![0; n], episodes: Vec::new() })
    }

    fn envs(&self) -> &dyn EvalEnvs {
        match &self.inner {
            Inner::Mujoco(v) => v,
            Inner::Other(b) => b.as_ref(),
        }
    }

    fn envs_mut(&mut self) -> &mut dyn EvalEnvs {
        match &mut self.inner {
            Inner::Mujoco(v) => v,
            Inner::Other(b) => b.as_mut(),
        }
    }
}

impl EvalEnvs for TracedEnvs {
    fn len(&self) -> usize {
        self.envs().len()
    }

    fn dims(&self) -> (usize, usize) {
        self.envs().dims()
    }

    fn label(&self) -> String {
        self.envs().label()
    }

    fn reset(&mut self, i: usize, rng: &mut Rng) -> Vec<f32> {
        let obs = self.envs_mut().reset(i, rng);
        let (qpos0, qvel0) = match &mut self.inner {
            Inner::Mujoco(v) => {
                let e = &v.envs_mut()[i];
                (e.qpos().to_vec(), e.qvel().to_vec())
            }
            Inner::Other(_) => (Vec::new(), Vec::new()),
        };
        self.slot[i] = self.episodes.len();
        self.episodes.push(EpisodeTrace {
            qpos0,
            qvel0,
            observations: obs.clone(),
            ..EpisodeTrace::default()
        });
        obs
    }

    fn step_some(&mut self, which: &[usize], actions: &[f32]) -> Result<Vec<StepResult>, EnvError> {
        let results = self.envs_mut().step_some(which, actions)?;
        let a = self.dims().1;
        for (k, (&i, r)) in which.iter().zip(&results).enumerate() {
            let ep = &mut self.episodes[self.slot[i]];
            ep.actions.extend_from_slice(&actions[k * a..(k + 1) * a]);
            ep.observations.extend_from_slice(&r.obs);
            ep.rewards.push(r.reward);
            (ep.terminated, ep.truncated) = (r.terminated, r.truncated);
        }
        Ok(results)
    }
}
