//! Pools in training-state files ([`maple_core::tensor_file`]): [`SequencePool::save`] /
//! [`SequencePool::load`] (every stored window and the FIFO cursor), and
//! [`EnvPool::save_hidden`] / [`EnvPool::load_hidden`] (only the per-step hidden states; the real
//! data itself is rebuilt from the dataset). Writes are atomic and stream from the pool's own
//! buffers; loads read straight into the pool, so no second copy is held in memory.

use std::path::Path;

use maple_core::tensor_file::{Digest, TensorFile, TensorFileWriter};

use super::{EnvPool, Extractor, PoolDims, PoolError, SequenceBatch, SequencePool};

/// The [`maple_core::tensor_file::KIND_KEY`] of [`SequencePool::save`] files.
pub const SEQUENCE_POOL_KIND: &str = "sequence_pool";
/// The [`maple_core::tensor_file::KIND_KEY`] of [`EnvPool::save_hidden`] files.
pub const ENV_POOL_HIDDEN_KIND: &str = "env_pool_hidden";

impl SequenceBatch {
    /// Every buffer with its name and per-row shape, in a fixed order.
    fn fields(&self) -> [(&'static str, &[f32], Vec<usize>); 10] {
        let PoolDims { obs_dim: s, act_dim: a, horizon: h, hidden: d } = self.dims;
        [
            ("observations", &self.observations, vec![h, s]),
            ("actions", &self.actions, vec![h, a]),
            ("last_actions", &self.last_actions, vec![h, a]),
            ("rewards", &self.rewards, vec![h]),
            ("last_rewards", &self.last_rewards, vec![h]),
            ("terminals", &self.terminals, vec![h]),
            ("valid", &self.valid, vec![h]),
            ("next_observations", &self.next_observations, vec![h, s]),
            ("policy_hidden", &self.policy_hidden, vec![d]),
            ("value_hidden", &self.value_hidden, vec![d]),
        ]
    }

    /// [`SequenceBatch::fields`], mutably.
    fn fields_mut(&mut self) -> [(&'static str, &mut [f32], Vec<usize>); 10] {
        let PoolDims { obs_dim: s, act_dim: a, horizon: h, hidden: d } = self.dims;
        [
            ("observations", &mut self.observations, vec![h, s]),
            ("actions", &mut self.actions, vec![h, a]),
            ("last_actions", &mut self.last_actions, vec![h, a]),
            ("rewards", &mut self.rewards, vec![h]),
            ("last_rewards", &mut self.last_rewards, vec![h]),
            ("terminals", &mut self.terminals, vec![h]),
            ("valid", &mut self.valid, vec![h]),
            ("next_observations", &mut self.next_observations, vec![h, s]),
            ("policy_hidden", &mut self.policy_hidden, vec![d]),
            ("value_hidden", &mut self.value_hidden, vec![d]),
        ]
    }
}

/// The one field a pool file may lack (files written before it existed).
const OPTIONAL_FIELD: &str = "last_rewards";

/// `[rows] ++ row_shape`.
fn with_rows(rows: usize, row_shape: &[usize]) -> Vec<usize> {
    std::iter::once(rows).chain(row_shape.iter().copied()).collect()
}

impl SequencePool {
    /// Writes the pool to `path` atomically (kind [`SEQUENCE_POOL_KIND`]): the stored rows of
    /// every field (`observations [len, H, S]`, ..., `policy_hidden [len, hidden]`, ...) and, as
    /// metadata, the dims, capacity, length and FIFO cursor. Slots at or past `len` are never written while
    /// the pool fills (the cursor equals `len` then), so only the first `len` rows are stored.
    pub fn save(&self, path: &Path) -> Result<(), PoolError> {
        let mut w = TensorFileWriter::new(SEQUENCE_POOL_KIND);
        for (name, values, row) in self.store.fields() {
            let per: usize = row.iter().product();
            w.tensor(name, &with_rows(self.len, &row), &values[..self.len * per]);
        }
        let PoolDims { obs_dim, act_dim, horizon, hidden } = self.store.dims;
        for (key, v) in [
            ("obs_dim", obs_dim),
            ("act_dim", act_dim),
            ("horizon", horizon),
            ("hidden", hidden),
            ("capacity", self.capacity()),
            ("len", self.len),
            ("head", self.head),
        ] {
            w.meta(key, v.to_string());
        }
        Ok(w.write(path)?)
    }

    /// Restores a pool written by [`SequencePool::save`]: pushing to and sampling from it then
    /// behaves exactly like the original. A damaged file, another kind of file, or shapes and
    /// cursors that do not fit the stored dims are errors naming the file.
    pub fn load(path: &Path) -> Result<SequencePool, PoolError> {
        let mut f = TensorFile::open(path)?;
        f.expect_kind(SEQUENCE_POOL_KIND)?;
        let dims = PoolDims {
            obs_dim: f.parse("obs_dim")?,
            act_dim: f.parse("act_dim")?,
            horizon: f.parse("horizon")?,
            hidden: f.parse("hidden")?,
        };
        let capacity: usize = f.parse("capacity")?;
        let len: usize = f.parse("len")?;
        let head: usize = f.parse("head")?;
        if len > capacity || head >= capacity.max(1) || (len < capacity && head != len) {
            return Err(f
                .error(format!(
                    "inconsistent FIFO state: len {len}, cursor {head}, capacity {capacity}"
                ))
                .into());
        }
        let mut pool = SequencePool::new(dims, capacity)?;
        // Files written before the pools stored the previous reward have no `last_rewards`:
        // their windows keep zeros there (only an extractor reading the reward looks at it, and
        // no such run predates the field).
        let present = |name: &str| name != OPTIONAL_FIELD || f.shape(name).is_some();
        for (name, _, row) in pool.store.fields() {
            if present(name) {
                f.check(name, &with_rows(len, &row))?;
            }
        }
        let wanted: Vec<bool> = pool.store.fields().iter().map(|(n, _, _)| present(n)).collect();
        for ((name, values, row), want) in pool.store.fields_mut().into_iter().zip(wanted) {
            if want {
                let per: usize = row.iter().product();
                f.read_into(name, &with_rows(len, &row), &mut values[..len * per])?;
            }
        }
        pool.len = len;
        pool.head = head;
        pool.store.rows = len;
        Ok(pool)
    }
}

impl EnvPool {
    /// A fingerprint of the real data the pool was built from (observations, previous actions,
    /// trajectory boundaries), so hidden states are never loaded into a pool of other data.
    fn data_fingerprint(&self) -> String {
        let mut d = Digest::new();
        d.update_f32(&self.obs);
        d.update_f32(&self.last_actions);
        d.update_u64(self.trajs.len() as u64);
        for &(start, len) in &self.trajs {
            d.update_u64(start as u64);
            d.update_u64(len as u64);
        }
        format!("{:016x}", d.finish())
    }

    /// Writes the per-step hidden states of both extractors (`policy_hidden`, `value_hidden`,
    /// `[M, hidden]`) to `path` atomically (kind [`ENV_POOL_HIDDEN_KIND`]), with the dims, the
    /// step count and a fingerprint of the real data. The real windows themselves are not saved:
    /// [`EnvPool::new`] rebuilds them from the dataset.
    pub fn save_hidden(&self, path: &Path) -> Result<(), PoolError> {
        let (m, d) = (self.steps(), self.dims().hidden);
        let mut w = TensorFileWriter::new(ENV_POOL_HIDDEN_KIND);
        w.tensor("policy_hidden", &[m, d], &self.policy_hidden)
            .tensor("value_hidden", &[m, d], &self.value_hidden)
            .meta("obs_dim", self.dims().obs_dim.to_string())
            .meta("act_dim", self.dims().act_dim.to_string())
            .meta("hidden", d.to_string())
            .meta("steps", m.to_string())
            .meta("data_fingerprint", self.data_fingerprint());
        Ok(w.write(path)?)
    }

    /// Replaces both extractors' per-step hidden states with those saved by
    /// [`EnvPool::save_hidden`] and updates every chunk's start state, exactly as the
    /// [`EnvPool::refresh_hidden`] that produced them did. The file must come from a pool of the
    /// same data: same observation, action and hidden widths, same number of steps, same data
    /// fingerprint (the window length `H` may differ). Everything is checked before anything is
    /// overwritten; only an I/O failure while reading can leave the states partly replaced.
    pub fn load_hidden(&mut self, path: &Path) -> Result<(), PoolError> {
        let mut f = TensorFile::open(path)?;
        f.expect_kind(ENV_POOL_HIDDEN_KIND)?;
        let PoolDims { obs_dim, act_dim, hidden, .. } = self.dims();
        let m = self.steps();
        for (key, want) in
            [("obs_dim", obs_dim), ("act_dim", act_dim), ("hidden", hidden), ("steps", m)]
        {
            let found: usize = f.parse(key)?;
            if found != want {
                return Err(f
                    .error(format!("saved for {key} = {found}, this pool has {key} = {want}"))
                    .into());
            }
        }
        let want = self.data_fingerprint();
        let found = f.meta("data_fingerprint")?;
        if found != want {
            return Err(f
                .error(format!(
                    "hidden states of other data (fingerprint {found}, this pool's data gives \
                     {want}): rebuild the pool from the run's own dataset"
                ))
                .into());
        }
        f.check("policy_hidden", &[m, hidden])?;
        f.check("value_hidden", &[m, hidden])?;
        f.read_into("policy_hidden", &[m, hidden], &mut self.policy_hidden)?;
        f.read_into("value_hidden", &[m, hidden], &mut self.value_hidden)?;
        self.sync_chunk_hidden(Extractor::Policy);
        self.sync_chunk_hidden(Extractor::Value);
        Ok(())
    }
}

#[cfg(test)]
mod tests;
