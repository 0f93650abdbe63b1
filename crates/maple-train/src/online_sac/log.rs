//! The recorded transition stream of a training run or a policy rollout (the D4RL layout before
//! it is written), and its exact storage inside a collection checkpoint.

use maple_core::tensor_file::{TensorFile, TensorFileError, TensorFileWriter};
use maple_env::StepResult;
use maple_env::mujoco::MujocoEnv;

/// One recorded transition stream, row-major columns (the D4RL layout before writing).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TransitionLog {
    /// `[N, S]`.
    pub observations: Vec<f32>,
    /// `[N, A]`.
    pub actions: Vec<f32>,
    /// `[N]`.
    pub rewards: Vec<f32>,
    /// `[N, S]`.
    pub next_observations: Vec<f32>,
    /// `[N]`: the step ended in a terminal state.
    pub terminals: Vec<bool>,
    /// `[N]`: the episode was cut here (1000-step limit, or the end of the collection).
    pub timeouts: Vec<bool>,
    /// `[N, nq]`: positions at the observation (before the action).
    pub qpos: Vec<f64>,
    /// `[N, nv]`.
    pub qvel: Vec<f64>,
    /// `[N]`: log π(a|s) of the behaviour policy that chose the action.
    pub action_log_probs: Vec<f32>,
}

impl TransitionLog {
    /// Rows.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    pub(crate) fn push(&mut self, obs: &[f32], a: &[f32], logp: f32, s: &StepResult) {
        self.observations.extend_from_slice(obs);
        self.actions.extend_from_slice(a);
        self.rewards.push(s.reward as f32);
        self.next_observations.extend_from_slice(&s.obs);
        self.terminals.push(s.terminated);
        self.timeouts.push(s.truncated);
        self.action_log_probs.push(logp);
    }

    pub(crate) fn push_state(&mut self, env: &MujocoEnv) {
        self.qpos.extend_from_slice(env.qpos());
        self.qvel.extend_from_slice(env.qvel());
    }

    /// Marks the last row as a timeout unless it is terminal, so the final partial episode has
    /// an explicit end.
    pub fn close(&mut self) {
        if let (Some(false), Some(o)) = (self.terminals.last(), self.timeouts.last_mut()) {
            *o = true;
        }
    }

    /// Appends another log (e.g. medium + expert).
    pub fn extend(&mut self, o: &TransitionLog) {
        self.observations.extend_from_slice(&o.observations);
        self.actions.extend_from_slice(&o.actions);
        self.rewards.extend_from_slice(&o.rewards);
        self.next_observations.extend_from_slice(&o.next_observations);
        self.terminals.extend_from_slice(&o.terminals);
        self.timeouts.extend_from_slice(&o.timeouts);
        self.qpos.extend_from_slice(&o.qpos);
        self.qvel.extend_from_slice(&o.qvel);
        self.action_log_probs.extend_from_slice(&o.action_log_probs);
    }

    /// Undiscounted returns of the complete episodes (ended by a terminal or a timeout).
    pub fn episode_returns(&self) -> Vec<f64> {
        let mut out = Vec::new();
        let mut r = 0.0;
        for i in 0..self.len() {
            r += f64::from(self.rewards[i]);
            if self.terminals[i] || self.timeouts[i] {
                out.push(r);
                r = 0.0;
            }
        }
        out
    }

    /// Adds the log's columns to a checkpoint file under `prefix`: `f32` columns as they are,
    /// flags as 0/1, and the `f64` columns (qpos, qvel) as their exact bit patterns
    /// ([`f64_bits`]), so a resumed collection writes the same bytes.
    pub(crate) fn put<'a>(
        &'a self,
        w: &mut TensorFileWriter<'a>,
        prefix: &str,
        s: usize,
        a: usize,
        q: usize,
    ) {
        let n = self.len();
        let flags = |v: &[bool]| v.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect();
        // The f32 columns are borrowed (no copy of the stream); flags and f64 bits are built.
        w.tensor(format!("{prefix}observations"), &[n, s], &self.observations)
            .tensor(format!("{prefix}actions"), &[n, a], &self.actions)
            .tensor(format!("{prefix}rewards"), &[n], &self.rewards)
            .tensor(format!("{prefix}next_observations"), &[n, s], &self.next_observations)
            .tensor(format!("{prefix}action_log_probs"), &[n], &self.action_log_probs)
            .tensor_owned(format!("{prefix}terminals"), &[n], flags(&self.terminals))
            .tensor_owned(format!("{prefix}timeouts"), &[n], flags(&self.timeouts))
            .tensor_owned(format!("{prefix}qpos"), &[n, 2 * q], f64_bits(&self.qpos))
            .tensor_owned(format!("{prefix}qvel"), &[n, 2 * q], f64_bits(&self.qvel));
        w.meta(format!("{prefix}len"), n.to_string());
    }

    /// Reads back what [`TransitionLog::put`] wrote; shapes that do not fit are errors.
    pub(crate) fn get(
        f: &mut TensorFile,
        prefix: &str,
        s: usize,
        a: usize,
        q: usize,
    ) -> Result<Self, TensorFileError> {
        let n: usize = f.parse(&format!("{prefix}len"))?;
        let mut col = |name: &str, width: usize| -> Result<Vec<f32>, TensorFileError> {
            let shape: Vec<usize> = if width == 1 { vec![n] } else { vec![n, width] };
            let mut v = vec![0.0; n * width];
            f.read_into(&format!("{prefix}{name}"), &shape, &mut v)?;
            Ok(v)
        };
        let flags = |v: Vec<f32>| v.into_iter().map(|x| x != 0.0).collect();
        Ok(TransitionLog {
            observations: col("observations", s)?,
            actions: col("actions", a)?,
            rewards: col("rewards", 1)?,
            next_observations: col("next_observations", s)?,
            terminals: flags(col("terminals", 1)?),
            timeouts: flags(col("timeouts", 1)?),
            qpos: from_f64_bits(&col("qpos", 2 * q)?),
            qvel: from_f64_bits(&col("qvel", 2 * q)?),
            action_log_probs: col("action_log_probs", 1)?,
        })
    }
}

/// The bit patterns of `f64` values as pairs of `f32` (low word first): training-state files
/// hold `f32` tensors only, and a bit copy (no arithmetic) keeps every value exact.
pub(crate) fn f64_bits(xs: &[f64]) -> Vec<f32> {
    let mut out = Vec::with_capacity(2 * xs.len());
    for x in xs {
        let b = x.to_bits();
        out.push(f32::from_bits(b as u32));
        out.push(f32::from_bits((b >> 32) as u32));
    }
    out
}

/// The inverse of [`f64_bits`].
pub(crate) fn from_f64_bits(xs: &[f32]) -> Vec<f64> {
    xs.chunks_exact(2)
        .map(|p| f64::from_bits(u64::from(p[0].to_bits()) | (u64::from(p[1].to_bits()) << 32)))
        .collect()
}
