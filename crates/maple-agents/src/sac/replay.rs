//! The replay buffer of online SAC and the minibatch every SAC update reads.

use std::path::Path;

use maple_core::Rng;
use maple_core::tensor_file::{TensorFile, TensorFileWriter};
use maple_data::PoolError;
use maple_data::pools::{SequenceBatch, real_rows};

use super::REPLAY_BUFFER_KIND;

/// A minibatch of transitions, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Rows.
    pub len: usize,
    /// `[len, S]`.
    pub obs: Vec<f32>,
    /// `[len, A]`.
    pub act: Vec<f32>,
    /// `[len]`.
    pub rew: Vec<f32>,
    /// `[len, S]`.
    pub next_obs: Vec<f32>,
    /// `[len]`: 1 where the transition ended in a terminal state (no bootstrap), else 0.
    pub done: Vec<f32>,
}

impl Batch {
    /// A zeroed batch of `len` rows.
    pub fn new(len: usize, obs_dim: usize, act_dim: usize) -> Self {
        Batch {
            len,
            obs: vec![0.0; len * obs_dim],
            act: vec![0.0; len * act_dim],
            rew: vec![0.0; len],
            next_obs: vec![0.0; len * obs_dim],
            done: vec![0.0; len],
        }
    }
}

/// A fixed-capacity FIFO replay buffer of transitions.
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    cap: usize,
    s: usize,
    a: usize,
    len: usize,
    head: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
}

impl ReplayBuffer {
    /// An empty buffer for `capacity` transitions.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        ReplayBuffer {
            cap: capacity,
            s: obs_dim,
            a: act_dim,
            len: 0,
            head: 0,
            obs: vec![0.0; capacity * obs_dim],
            act: vec![0.0; capacity * act_dim],
            rew: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            done: vec![0.0; capacity],
        }
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Most transitions stored.
    pub fn capacity(&self) -> usize {
        self.cap
    }

    /// Writes the buffer to `path` atomically ([`maple_core::tensor_file`], kind
    /// [`REPLAY_BUFFER_KIND`]): the stored transitions (`obs [len, S]`, `act [len, A]`,
    /// `rew [len]`, `next_obs [len, S]`, `done [len]`) and, as metadata, the capacity, widths,
    /// length and FIFO cursor. While the buffer fills the cursor equals `len` and later slots
    /// are unwritten, so only the first `len` rows are stored.
    pub fn save(&self, path: &Path) -> Result<(), PoolError> {
        let (n, s, a) = (self.len, self.s, self.a);
        let mut w = TensorFileWriter::new(REPLAY_BUFFER_KIND);
        w.tensor("obs", &[n, s], &self.obs[..n * s])
            .tensor("act", &[n, a], &self.act[..n * a])
            .tensor("rew", &[n], &self.rew[..n])
            .tensor("next_obs", &[n, s], &self.next_obs[..n * s])
            .tensor("done", &[n], &self.done[..n]);
        for (key, v) in [
            ("capacity", self.cap),
            ("obs_dim", s),
            ("act_dim", a),
            ("len", n),
            ("head", self.head),
        ] {
            w.meta(key, v.to_string());
        }
        Ok(w.write(path)?)
    }

    /// Restores a buffer written by [`ReplayBuffer::save`]; pushing and sampling then behave
    /// exactly like the original. A damaged file, another kind of file, or shapes and cursors
    /// that do not fit are errors naming the file.
    pub fn load(path: &Path) -> Result<Self, PoolError> {
        let mut f = TensorFile::open(path)?;
        f.expect_kind(REPLAY_BUFFER_KIND)?;
        let cap: usize = f.parse("capacity")?;
        let (s, a): (usize, usize) = (f.parse("obs_dim")?, f.parse("act_dim")?);
        let (n, head): (usize, usize) = (f.parse("len")?, f.parse("head")?);
        if cap == 0 || s == 0 || a == 0 || n > cap || head >= cap || (n < cap && head != n) {
            return Err(f
                .error(format!(
                    "inconsistent replay buffer: capacity {cap}, obs_dim {s}, act_dim {a}, \
                     len {n}, cursor {head}"
                ))
                .into());
        }
        for (name, shape) in [
            ("obs", vec![n, s]),
            ("act", vec![n, a]),
            ("rew", vec![n]),
            ("next_obs", vec![n, s]),
            ("done", vec![n]),
        ] {
            f.check(name, &shape)?;
        }
        let mut buf = ReplayBuffer::new(cap, s, a);
        f.read_into("obs", &[n, s], &mut buf.obs[..n * s])?;
        f.read_into("act", &[n, a], &mut buf.act[..n * a])?;
        f.read_into("rew", &[n], &mut buf.rew[..n])?;
        f.read_into("next_obs", &[n, s], &mut buf.next_obs[..n * s])?;
        f.read_into("done", &[n], &mut buf.done[..n])?;
        buf.len = n;
        buf.head = head;
        Ok(buf)
    }

    /// Adds one transition, overwriting the oldest when full. `terminated` = the MDP ended
    /// (not a time-limit truncation).
    pub fn push(&mut self, obs: &[f32], act: &[f32], rew: f32, next_obs: &[f32], terminated: bool) {
        let (i, s, a) = (self.head, self.s, self.a);
        self.obs[i * s..(i + 1) * s].copy_from_slice(obs);
        self.act[i * a..(i + 1) * a].copy_from_slice(act);
        self.rew[i] = rew;
        self.next_obs[i * s..(i + 1) * s].copy_from_slice(next_obs);
        self.done[i] = if terminated { 1.0 } else { 0.0 };
        self.head = (self.head + 1) % self.cap;
        self.len = (self.len + 1).min(self.cap);
    }

    /// Fills `out` with `n` rows drawn uniformly with replacement (its `len` becomes `n`).
    ///
    /// # Panics
    /// If the buffer is empty or `out` has fewer than `n` rows.
    pub fn sample(&self, n: usize, rng: &mut Rng, out: &mut Batch) {
        self.sample_into(n, 0, rng, out);
        out.len = n;
    }

    /// Draws `n` transitions uniformly with replacement into rows `offset..offset + n` of `out`
    /// (its `len` is left to the caller).
    ///
    /// # Panics
    /// If the buffer is empty or `out` has fewer than `offset + n` rows.
    pub fn sample_into(&self, n: usize, offset: usize, rng: &mut Rng, out: &mut Batch) {
        assert!(self.len > 0, "sampling an empty replay buffer");
        let (s, a) = (self.s, self.a);
        for r in offset..offset + n {
            let i = rng.below(self.len);
            out.obs[r * s..(r + 1) * s].copy_from_slice(&self.obs[i * s..(i + 1) * s]);
            out.act[r * a..(r + 1) * a].copy_from_slice(&self.act[i * a..(i + 1) * a]);
            out.rew[r] = self.rew[i];
            out.next_obs[r * s..(r + 1) * s].copy_from_slice(&self.next_obs[i * s..(i + 1) * s]);
            out.done[r] = self.done[i];
        }
    }

    /// Pushes every valid step of model-rollout windows (`valid` 1), in row-major step order:
    /// the transitions a plain-SAC agent learns from (MOPO's model buffer).
    pub fn push_windows(&mut self, w: &SequenceBatch) {
        let (s, a) = (self.s, self.a);
        for k in 0..w.rows * w.dims.horizon {
            if w.valid[k] > 0.0 {
                self.push(
                    &w.observations[k * s..(k + 1) * s],
                    &w.actions[k * a..(k + 1) * a],
                    w.rewards[k],
                    &w.next_observations[k * s..(k + 1) * s],
                    w.terminals[k] > 0.0,
                );
            }
        }
    }
}

/// Fills `out` with `batch` rows as [`maple_data::pools::sample_mixed`] does for window pools:
/// the first [`real_rows`]`(batch, real_ratio)` drawn from `real`, the rest from `model` (every
/// row real while `model` is empty); real rows are drawn first, then model rows, from `rng`.
pub fn sample_mixed(
    real: &ReplayBuffer,
    model: &ReplayBuffer,
    batch: usize,
    real_ratio: f64,
    rng: &mut Rng,
    out: &mut Batch,
) {
    let n_real = if model.is_empty() { batch } else { real_rows(batch, real_ratio) };
    real.sample_into(n_real, 0, rng, out);
    if n_real < batch {
        model.sample_into(batch - n_real, n_real, rng, out);
    }
    out.len = batch;
}

#[cfg(test)]
mod tests;
