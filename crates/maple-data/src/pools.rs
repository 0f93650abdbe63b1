//! MAPLE's sequence pools (`docs/REFERENCES.md` R2.5, R2.6): fixed-length windows of
//! `H` steps that the context-aware SAC replays from stored GRU hidden states.
//!
//! * [`SequencePool`] — flat typed storage `[rows, H, dim]` with FIFO ring writes and uniform row
//!   sampling into a preallocated [`SequenceBatch`]. The *model pool* (rollout windows, default
//!   250,000 rows) is one of these.
//! * [`EnvPool`] — the real data: every trajectory cut into consecutive chunks of at most `H`
//!   steps (zero-padded, `valid = 0` on padding), plus the hidden state of each extractor
//!   *before every real step*, so a chunk's start state and any rollout start's state can be read.
//!   [`EnvPool::refresh_hidden`] recomputes them over whole trajectories with a caller-supplied
//!   recurrent function (the current GRU), as the reference does every 4 epochs.
//! * [`sample_mixed`] — a batch of `int(n · real_ratio)` env rows followed by model rows.
//!
//! Hidden states are stored per row (the window's *start* state), not per column as the
//! reference's `[rows, H, 128]` fields: only column 0 is ever read (`docs/REFERENCES.md` R2.5), and this cuts the
//! model pool's hidden storage from 2.5 GB to 256 MB at the default sizes.
//!
//! Validity masks are prefixes (`1…1 0…0`): a window ends at a trajectory end or a rollout
//! termination. Every random draw takes an explicit [`Rng`].
//!
//! For resuming training, [`SequencePool::save`] / [`SequencePool::load`] store a whole pool and
//! [`EnvPool::save_hidden`] / [`EnvPool::load_hidden`] the env pool's hidden states (the real
//! windows are rebuilt from the dataset), in digest-checked [`maple_core::tensor_file`] files.

use maple_core::Rng;
use maple_core::tensor_file::TensorFileError;
use serde::{Deserialize, Serialize};

use crate::segment::Trajectories;

mod state;
pub use state::{ENV_POOL_HIDDEN_KIND, SEQUENCE_POOL_KIND};

/// What can go wrong building, filling or sampling a pool.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoolError {
    /// A dimension or capacity is zero, or a ratio is out of range.
    #[error("invalid pool setting {field} = {value}: {why}")]
    Config {
        /// The setting.
        field: &'static str,
        /// Its value, as written.
        value: String,
        /// What a valid value is.
        why: &'static str,
    },
    /// A buffer's length does not match the pool's dimensions.
    #[error("shape mismatch in {what}: expected {expected} values, got {actual}")]
    Shape {
        /// Which buffer.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        actual: usize,
    },
    /// Sampling from a pool that holds no row (or no real step).
    #[error("cannot sample from an empty {0}")]
    Empty(&'static str),
    /// A batch is too small for the requested rows.
    #[error("batch capacity {capacity} rows, {requested} requested")]
    BatchTooSmall {
        /// Rows the batch can hold.
        capacity: usize,
        /// Rows asked for.
        requested: usize,
    },
    /// Saving or loading a pool failed: I/O, a damaged file, a file of another kind, or one
    /// whose shapes do not fit.
    #[error("pool state file {0}")]
    File(#[from] TensorFileError),
}

/// Dimensions shared by pools and batches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PoolDims {
    /// Observation width `S`.
    pub obs_dim: usize,
    /// Action width `A`.
    pub act_dim: usize,
    /// Window length `H` (the rollout horizon; reference: 10 or 20).
    pub horizon: usize,
    /// Hidden width of each context extractor's GRU. Reference: 128.
    pub hidden: usize,
}

impl PoolDims {
    /// Dimensions with the reference hidden width of 128.
    pub fn new(obs_dim: usize, act_dim: usize, horizon: usize) -> Self {
        PoolDims { obs_dim, act_dim, horizon, hidden: 128 }
    }

    fn validate(&self) -> Result<(), PoolError> {
        for (field, v) in [
            ("obs_dim", self.obs_dim),
            ("act_dim", self.act_dim),
            ("horizon", self.horizon),
            ("hidden", self.hidden),
        ] {
            if v == 0 {
                return Err(PoolError::Config {
                    field,
                    value: "0".into(),
                    why: "must be positive",
                });
            }
        }
        Ok(())
    }
}

/// A batch of `rows` windows of `H` steps, row-major, preallocated for `capacity` rows. Also the
/// borrowed form in which rows are pushed into a [`SequencePool`].
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceBatch {
    /// Dimensions.
    pub dims: PoolDims,
    /// Rows in use (≤ capacity).
    pub rows: usize,
    /// `[rows, H, S]`: `s_t`.
    pub observations: Vec<f32>,
    /// `[rows, H, A]`: `a_t`.
    pub actions: Vec<f32>,
    /// `[rows, H, A]`: `a_{t−1}` (zero at a trajectory start).
    pub last_actions: Vec<f32>,
    /// `[rows, H]`: `r_t` (model rows: penalised and clipped).
    pub rewards: Vec<f32>,
    /// `[rows, H]`: `r_{t−1}`, the reward the previous step produced as an environment would
    /// report it (model rows: the model's reward, unpenalised; zero at a trajectory start) — the
    /// extractors' third input where they read one.
    pub last_rewards: Vec<f32>,
    /// `[rows, H]`: 1 where `s_{t+1}` is terminal (no bootstrap).
    pub terminals: Vec<f32>,
    /// `[rows, H]`: 1 on real steps, 0 on padding; a prefix mask.
    pub valid: Vec<f32>,
    /// `[rows, H, S]`: `s_{t+1}`.
    pub next_observations: Vec<f32>,
    /// `[rows, hidden]`: the policy extractor's hidden state before column 0.
    pub policy_hidden: Vec<f32>,
    /// `[rows, hidden]`: the value extractor's hidden state before column 0.
    pub value_hidden: Vec<f32>,
}

impl SequenceBatch {
    /// A zeroed batch able to hold `capacity` rows; `rows = capacity`.
    pub fn new(dims: PoolDims, capacity: usize) -> Self {
        let (h, s, a, d) = (dims.horizon, dims.obs_dim, dims.act_dim, dims.hidden);
        let n = capacity;
        SequenceBatch {
            dims,
            rows: n,
            observations: vec![0.0; n * h * s],
            actions: vec![0.0; n * h * a],
            last_actions: vec![0.0; n * h * a],
            rewards: vec![0.0; n * h],
            last_rewards: vec![0.0; n * h],
            terminals: vec![0.0; n * h],
            valid: vec![0.0; n * h],
            next_observations: vec![0.0; n * h * s],
            policy_hidden: vec![0.0; n * d],
            value_hidden: vec![0.0; n * d],
        }
    }

    /// Rows the buffers can hold.
    pub fn capacity(&self) -> usize {
        self.valid.len() / self.dims.horizon.max(1)
    }

    /// Number of valid `(row, t)` entries among the first `rows` rows.
    pub fn valid_count(&self) -> usize {
        self.valid[..self.rows * self.dims.horizon].iter().filter(|&&v| v > 0.0).count()
    }

    /// Errors unless every buffer holds exactly `capacity()` rows' worth of values.
    pub fn check_shapes(&self) -> Result<(), PoolError> {
        let n = self.capacity();
        let (h, s, a, d) =
            (self.dims.horizon, self.dims.obs_dim, self.dims.act_dim, self.dims.hidden);
        for (what, len, per) in [
            ("observations", self.observations.len(), h * s),
            ("actions", self.actions.len(), h * a),
            ("last_actions", self.last_actions.len(), h * a),
            ("rewards", self.rewards.len(), h),
            ("last_rewards", self.last_rewards.len(), h),
            ("terminals", self.terminals.len(), h),
            ("next_observations", self.next_observations.len(), h * s),
            ("policy_hidden", self.policy_hidden.len(), d),
            ("value_hidden", self.value_hidden.len(), d),
        ] {
            if len != n * per {
                return Err(PoolError::Shape { what, expected: n * per, actual: len });
            }
        }
        if self.rows > n {
            return Err(PoolError::BatchTooSmall { capacity: n, requested: self.rows });
        }
        Ok(())
    }

    /// Copies row `src_row` of `src` into row `dst_row` of `self` (same dims).
    fn copy_row_from(&mut self, dst_row: usize, src: &SequenceBatch, src_row: usize) {
        copy_row(self, dst_row, src, src_row);
    }
}

/// Anything laid out as `SequenceBatch` fields: the pool's storage and batches share one layout.
fn copy_row(dst: &mut SequenceBatch, i: usize, src: &SequenceBatch, j: usize) {
    let PoolDims { obs_dim: s, act_dim: a, horizon: h, hidden: d } = dst.dims;
    let cp = |dv: &mut Vec<f32>, sv: &Vec<f32>, w: usize| {
        dv[i * w..(i + 1) * w].copy_from_slice(&sv[j * w..(j + 1) * w]);
    };
    cp(&mut dst.observations, &src.observations, h * s);
    cp(&mut dst.actions, &src.actions, h * a);
    cp(&mut dst.last_actions, &src.last_actions, h * a);
    cp(&mut dst.rewards, &src.rewards, h);
    cp(&mut dst.last_rewards, &src.last_rewards, h);
    cp(&mut dst.terminals, &src.terminals, h);
    cp(&mut dst.valid, &src.valid, h);
    cp(&mut dst.next_observations, &src.next_observations, h * s);
    cp(&mut dst.policy_hidden, &src.policy_hidden, d);
    cp(&mut dst.value_hidden, &src.value_hidden, d);
}

/// A fixed-capacity FIFO pool of `H`-step windows (the model pool; also the storage of the
/// [`EnvPool`]). Writes go to a ring: once full, the oldest row is overwritten first.
#[derive(Clone, Debug)]
pub struct SequencePool {
    store: SequenceBatch,
    len: usize,
    head: usize,
}

/// The reference model-pool capacity: 5 epochs × 50,000 rollouts (`docs/REFERENCES.md` R2.5).
pub const MODEL_POOL_ROWS: usize = 250_000;

impl SequencePool {
    /// An empty pool for `capacity` rows (the model pool: [`MODEL_POOL_ROWS`]).
    pub fn new(dims: PoolDims, capacity: usize) -> Result<Self, PoolError> {
        dims.validate()?;
        if capacity == 0 {
            return Err(PoolError::Config {
                field: "capacity",
                value: "0".into(),
                why: "must be positive",
            });
        }
        let mut store = SequenceBatch::new(dims, capacity);
        store.rows = 0;
        Ok(SequencePool { store, len: 0, head: 0 })
    }

    /// Dimensions.
    pub fn dims(&self) -> PoolDims {
        self.store.dims
    }

    /// Rows stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no row is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum rows.
    pub fn capacity(&self) -> usize {
        self.store.capacity()
    }

    /// The storage slot the next write goes to.
    pub fn head(&self) -> usize {
        self.head
    }

    /// The raw storage: row `i` of these buffers is storage slot `i` (slots `≥ len()` are
    /// zero until written). Read-only.
    pub fn storage(&self) -> &SequenceBatch {
        &self.store
    }

    /// Appends the first `rows.rows` rows of `rows` in order, overwriting the oldest rows once
    /// full. Returns the first storage slot written: row `j` went to slot
    /// `(start + j) % capacity()` (the slots wrap around the ring).
    pub fn push(&mut self, rows: &SequenceBatch) -> Result<usize, PoolError> {
        if rows.dims != self.store.dims {
            return Err(PoolError::Shape {
                what: "pushed rows' dims (S·A·H·hidden)",
                expected: dims_code(self.store.dims),
                actual: dims_code(rows.dims),
            });
        }
        rows.check_shapes()?;
        let start = self.head;
        for j in 0..rows.rows {
            self.store.copy_row_from(self.head, rows, j);
            self.head = (self.head + 1) % self.capacity();
            self.len = (self.len + 1).min(self.capacity());
        }
        self.store.rows = self.len;
        Ok(start)
    }

    /// Fills rows `at .. at + n` of `out` with rows drawn uniformly with replacement, and sets
    /// `out.rows = at + n`.
    pub fn sample_into(
        &self,
        n: usize,
        at: usize,
        rng: &mut Rng,
        out: &mut SequenceBatch,
    ) -> Result<(), PoolError> {
        if n == 0 {
            out.rows = at;
            return Ok(());
        }
        if self.len == 0 {
            return Err(PoolError::Empty("sequence pool"));
        }
        if out.dims != self.store.dims {
            return Err(PoolError::Shape {
                what: "batch dims (S·A·H·hidden)",
                expected: dims_code(self.store.dims),
                actual: dims_code(out.dims),
            });
        }
        if at + n > out.capacity() {
            return Err(PoolError::BatchTooSmall { capacity: out.capacity(), requested: at + n });
        }
        for r in at..at + n {
            let i = rng.below(self.len);
            out.copy_row_from(r, &self.store, i);
        }
        out.rows = at + n;
        Ok(())
    }

    /// `n` rows drawn uniformly with replacement into rows `0..n` of `out`.
    pub fn sample(
        &self,
        n: usize,
        rng: &mut Rng,
        out: &mut SequenceBatch,
    ) -> Result<(), PoolError> {
        self.sample_into(n, 0, rng, out)
    }
}

/// A compact code of the dims for shape errors.
fn dims_code(d: PoolDims) -> usize {
    d.obs_dim * 1_000_000_000 + d.act_dim * 1_000_000 + d.horizon * 1_000 + d.hidden
}

/// Which context extractor's stored hidden states.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Extractor {
    /// The policy's (`lstm_net_p` / `policy_gru`).
    Policy,
    /// The critics' (`lstm_net_v` / `value_gru`).
    Value,
}

/// Rollout start points drawn from the env pool: `[n, S]`, `[n, A]`, `[n, hidden]` ×2.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutStarts {
    /// Starts in use.
    pub n: usize,
    /// `[n, S]`: `s_t`.
    pub observations: Vec<f32>,
    /// `[n, A]`: `a_{t−1}`.
    pub last_actions: Vec<f32>,
    /// `[n]`: `r_{t−1}` (zero at a trajectory start).
    pub last_rewards: Vec<f32>,
    /// `[n, hidden]`: the policy extractor's state before step t.
    pub policy_hidden: Vec<f32>,
    /// `[n, hidden]`: the value extractor's state before step t.
    pub value_hidden: Vec<f32>,
    /// `[n]`: the transition index each start came from.
    pub steps: Vec<usize>,
    /// `[n]`, optional: the model member each row is rolled out in for all its steps (the
    /// context read-out of Appendix F.5 fixes one member per trajectory); `None`: the rollout's
    /// model choice draws them.
    pub members: Option<Vec<usize>>,
}

impl RolloutStarts {
    /// Zeroed storage for `n` starts.
    pub fn new(dims: PoolDims, n: usize) -> Self {
        RolloutStarts {
            n,
            observations: vec![0.0; n * dims.obs_dim],
            last_actions: vec![0.0; n * dims.act_dim],
            last_rewards: vec![0.0; n],
            policy_hidden: vec![0.0; n * dims.hidden],
            value_hidden: vec![0.0; n * dims.hidden],
            steps: vec![0; n],
            members: None,
        }
    }
}

/// The env pool: real trajectories as `H`-step chunks plus per-step extractor hidden states.
#[derive(Clone, Debug)]
pub struct EnvPool {
    pool: SequencePool,
    /// `[M, S]` observations of every real step, in trajectory order.
    obs: Vec<f32>,
    /// `[M, A]` previous actions of every real step.
    last_actions: Vec<f32>,
    /// `[M]` previous rewards of every real step.
    last_rewards: Vec<f32>,
    /// Trajectory row ranges `(start, len)` into the step arrays.
    trajs: Vec<(usize, usize)>,
    /// `[rows]`: first step index of each chunk.
    chunk_start: Vec<usize>,
    /// `[M, hidden]`: policy hidden state before each step.
    policy_hidden: Vec<f32>,
    /// `[M, hidden]`: value hidden state before each step.
    value_hidden: Vec<f32>,
}

/// Width of the extractors' input beyond `S + A`: the previous reward `r_{t−1}`, always in the
/// encoder's rows (an extractor that does not read it skips that column).
pub const EXTRACTOR_INPUT_EXTRA: usize = 1;

/// A recurrent encoder for [`EnvPool::refresh_hidden`]: given `inputs[B, T, S + A + 1]` (rows
/// `concat(s_t, a_{t−1}, r_{t−1})`, zero-padded past each row's length), `lengths[B]`, `B` and `T`, write
/// `out[B, T, hidden]` = the hidden state *after* each step, starting from zeros. Values past a
/// row's length are ignored.
pub trait SequenceEncoder {
    /// Runs the encoder; see the trait docs.
    fn encode(
        &mut self,
        inputs: &[f32],
        lengths: &[usize],
        batch: usize,
        steps: usize,
        out: &mut [f32],
    );
}

impl<F: FnMut(&[f32], &[usize], usize, usize, &mut [f32])> SequenceEncoder for F {
    fn encode(
        &mut self,
        inputs: &[f32],
        lengths: &[usize],
        batch: usize,
        steps: usize,
        out: &mut [f32],
    ) {
        self(inputs, lengths, batch, steps, out)
    }
}

/// The reference's padded-batch size for hidden-state inference (trajectories per batch).
pub const REFRESH_BATCH_TRAJECTORIES: usize = 400;

impl EnvPool {
    /// Cuts every trajectory of `traj` into consecutive chunks of at most `dims.horizon` steps
    /// (a new chunk starts at a trajectory start or after `H` steps), zero-padded with
    /// `valid = 0`. All hidden states start at zero; call [`EnvPool::refresh_hidden`] to infer
    /// them with the current extractors. Every chunk is kept (the official code's ring cap of
    /// `floor(N/H)·1.2` rows, which drops the oldest chunks of 2M-row datasets, is not
    /// reproduced).
    pub fn new(traj: &Trajectories, dims: PoolDims) -> Result<Self, PoolError> {
        dims.validate()?;
        let t = &traj.transitions;
        if t.obs_dim != dims.obs_dim || t.act_dim != dims.act_dim {
            return Err(PoolError::Shape {
                what: "trajectory obs_dim·act_dim",
                expected: dims.obs_dim * 1000 + dims.act_dim,
                actual: t.obs_dim * 1000 + t.act_dim,
            });
        }
        let m = t.len();
        if m == 0 {
            return Err(PoolError::Empty("dataset (no transitions)"));
        }
        let (h, s, a) = (dims.horizon, dims.obs_dim, dims.act_dim);
        let trajs: Vec<(usize, usize)> = traj.ranges().map(|r| (r.start, r.len())).collect();
        let rows: usize = trajs.iter().map(|&(_, l)| l.div_ceil(h)).sum();
        let mut batch = SequenceBatch::new(dims, rows);
        let mut chunk_start = Vec::with_capacity(rows);
        let mut r = 0;
        for &(start, len) in &trajs {
            let mut c = start;
            while c < start + len {
                let l = h.min(start + len - c);
                chunk_start.push(c);
                for k in 0..l {
                    let i = c + k;
                    let o = r * h + k;
                    batch.observations[o * s..(o + 1) * s].copy_from_slice(t.observation(i));
                    batch.actions[o * a..(o + 1) * a].copy_from_slice(t.action(i));
                    batch.last_actions[o * a..(o + 1) * a]
                        .copy_from_slice(&traj.last_actions[i * a..(i + 1) * a]);
                    batch.next_observations[o * s..(o + 1) * s]
                        .copy_from_slice(t.next_observation(i));
                    batch.rewards[o] = t.rewards[i];
                    batch.last_rewards[o] = traj.last_rewards[i];
                    batch.terminals[o] = if t.terminals[i] { 1.0 } else { 0.0 };
                    batch.valid[o] = 1.0;
                }
                c += l;
                r += 1;
            }
        }
        let mut pool = SequencePool::new(dims, rows)?;
        pool.push(&batch)?;
        Ok(EnvPool {
            pool,
            obs: t.observations.clone(),
            last_actions: traj.last_actions.clone(),
            last_rewards: traj.last_rewards.clone(),
            trajs,
            chunk_start,
            policy_hidden: vec![0.0; m * dims.hidden],
            value_hidden: vec![0.0; m * dims.hidden],
        })
    }

    /// Dimensions.
    pub fn dims(&self) -> PoolDims {
        self.pool.dims()
    }

    /// The chunks as a sequence pool (row `i` = chunk `i`).
    pub fn pool(&self) -> &SequencePool {
        &self.pool
    }

    /// Number of chunks (rows).
    pub fn rows(&self) -> usize {
        self.pool.len()
    }

    /// Number of real steps M.
    pub fn steps(&self) -> usize {
        self.chunk_start_len()
    }

    fn chunk_start_len(&self) -> usize {
        self.obs.len() / self.dims().obs_dim
    }

    /// First step index of chunk `row`.
    pub fn chunk_start(&self, row: usize) -> usize {
        self.chunk_start[row]
    }

    /// Trajectories as `(first step, length)`.
    pub fn trajectories(&self) -> &[(usize, usize)] {
        &self.trajs
    }

    /// The stored hidden state of `which` extractor before real step `step`, `[hidden]`.
    pub fn hidden(&self, which: Extractor, step: usize) -> &[f32] {
        let d = self.dims().hidden;
        let all = match which {
            Extractor::Policy => &self.policy_hidden,
            Extractor::Value => &self.value_hidden,
        };
        &all[step * d..(step + 1) * d]
    }

    /// Recomputes `which` extractor's hidden states: runs `encoder` from a zero state over every
    /// **whole** trajectory, in padded batches of `batch_trajectories` trajectories (reference:
    /// 400), and stores the outputs shifted by one (the state before step t = the output after
    /// step t − 1; zero at a trajectory start). Then copies each chunk's start state into the
    /// pool's per-row hidden field. Allocates its scratch per call (it runs every 4 epochs).
    pub fn refresh_hidden(
        &mut self,
        which: Extractor,
        batch_trajectories: usize,
        encoder: &mut impl SequenceEncoder,
    ) -> Result<(), PoolError> {
        if batch_trajectories == 0 {
            return Err(PoolError::Config {
                field: "batch_trajectories",
                value: "0".into(),
                why: "must be positive",
            });
        }
        let PoolDims { obs_dim: s, act_dim: a, hidden: d, .. } = self.dims();
        let inw = EXTRACTOR_INPUT_EXTRA + s + a;
        let store = match which {
            Extractor::Policy => &mut self.policy_hidden,
            Extractor::Value => &mut self.value_hidden,
        };
        for group in self.trajs.chunks(batch_trajectories) {
            let b = group.len();
            let t_max = group.iter().map(|&(_, l)| l).max().unwrap_or(0);
            let mut x = vec![0.0f32; b * t_max * inw];
            let mut out = vec![0.0f32; b * t_max * d];
            let lengths: Vec<usize> = group.iter().map(|&(_, l)| l).collect();
            for (row, &(start, len)) in group.iter().enumerate() {
                for k in 0..len {
                    let i = start + k;
                    let o = (row * t_max + k) * inw;
                    x[o..o + s].copy_from_slice(&self.obs[i * s..(i + 1) * s]);
                    x[o + s..o + s + a].copy_from_slice(&self.last_actions[i * a..(i + 1) * a]);
                    x[o + s + a] = self.last_rewards[i];
                }
            }
            encoder.encode(&x, &lengths, b, t_max, &mut out);
            for (row, &(start, len)) in group.iter().enumerate() {
                store[start * d..(start + 1) * d].fill(0.0);
                for k in 1..len {
                    let src = (row * t_max + k - 1) * d;
                    store[(start + k) * d..(start + k + 1) * d].copy_from_slice(&out[src..src + d]);
                }
            }
        }
        self.sync_chunk_hidden(which);
        Ok(())
    }

    /// Copies each chunk's start state (the per-step state at its first step) into the pool's
    /// per-row hidden field of `which` extractor.
    fn sync_chunk_hidden(&mut self, which: Extractor) {
        let d = self.dims().hidden;
        let (field, store) = match which {
            Extractor::Policy => (&mut self.pool.store.policy_hidden, &self.policy_hidden),
            Extractor::Value => (&mut self.pool.store.value_hidden, &self.value_hidden),
        };
        for (r, &c) in self.chunk_start.iter().enumerate() {
            field[r * d..(r + 1) * d].copy_from_slice(&store[c * d..(c + 1) * d]);
        }
    }

    /// Fills `out` with `out.n` rollout starts drawn uniformly over all real steps (equivalent
    /// to the reference's two-stage draw: a chunk with probability ∝ its valid steps, then a
    /// uniform valid column): `s_t`, `a_{t−1}` and both stored hidden states.
    pub fn sample_starts(&self, rng: &mut Rng, out: &mut RolloutStarts) -> Result<(), PoolError> {
        let PoolDims { obs_dim: s, act_dim: a, hidden: d, .. } = self.dims();
        let m = self.steps();
        if m == 0 {
            return Err(PoolError::Empty("env pool"));
        }
        for r in 0..out.n {
            let i = rng.below(m);
            out.steps[r] = i;
            out.observations[r * s..(r + 1) * s].copy_from_slice(&self.obs[i * s..(i + 1) * s]);
            out.last_actions[r * a..(r + 1) * a]
                .copy_from_slice(&self.last_actions[i * a..(i + 1) * a]);
            out.last_rewards[r] = self.last_rewards[i];
            out.policy_hidden[r * d..(r + 1) * d]
                .copy_from_slice(&self.policy_hidden[i * d..(i + 1) * d]);
            out.value_hidden[r * d..(r + 1) * d]
                .copy_from_slice(&self.value_hidden[i * d..(i + 1) * d]);
        }
        Ok(())
    }
}

/// Real rows in a mixed batch: `int(batch · real_ratio)` (reference: `int(256 · 0.05) = 12`).
pub fn real_rows(batch: usize, real_ratio: f64) -> usize {
    (batch as f64 * real_ratio) as usize
}

/// Fills `out` with `batch` rows: the first [`real_rows`]`(batch, real_ratio)` drawn uniformly
/// from the env pool's chunks, the rest uniformly from the model pool (reference: 0.05). With an
/// empty model pool every row is real. Env rows are drawn first, then model rows, from `rng`.
pub fn sample_mixed(
    env: &EnvPool,
    model: &SequencePool,
    batch: usize,
    real_ratio: f64,
    rng: &mut Rng,
    out: &mut SequenceBatch,
) -> Result<(), PoolError> {
    if !(0.0..=1.0).contains(&real_ratio) {
        return Err(PoolError::Config {
            field: "real_ratio",
            value: real_ratio.to_string(),
            why: "must lie in [0, 1]",
        });
    }
    let n_real = if model.is_empty() { batch } else { real_rows(batch, real_ratio) };
    env.pool.sample_into(n_real, 0, rng, out)?;
    model.sample_into(batch - n_real, n_real, rng, out)
}

#[cfg(test)]
mod tests;
