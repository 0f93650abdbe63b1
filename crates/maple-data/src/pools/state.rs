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
mod tests {
    use super::super::tests::{dims, rows_with_tag, toy, toy_encoder};
    use super::*;
    use maple_core::Rng;
    use std::path::PathBuf;

    fn tmp(test: &str) -> PathBuf {
        let d = std::env::temp_dir()
            .join(format!("maple-data-pool-state-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Rows with random contents (every field), so nothing can match by accident.
    fn random_rows(n: usize, rng: &mut Rng) -> SequenceBatch {
        let mut b = rows_with_tag(n, 0.0);
        for (_, v, _) in b.fields_mut() {
            v.iter_mut().for_each(|x| *x = rng.normal());
        }
        b
    }

    #[test]
    fn sequence_pool_round_trip_then_continue_equals_never_saved() {
        let dir = tmp("seq");
        // Partly filled (len < capacity) and wrapped (cursor mid-ring).
        for pushes in [3, 4 + 5 + 3] {
            let mut rng = Rng::new(31);
            let mut original = SequencePool::new(dims(), 7).unwrap();
            let mut left = pushes;
            while left > 0 {
                let k = left.min(4);
                original.push(&random_rows(k, &mut rng)).unwrap();
                left -= k;
            }
            let path = dir.join(format!("pool-{pushes}.safetensors"));
            original.save(&path).unwrap();
            let mut loaded = SequencePool::load(&path).unwrap();
            assert_eq!(
                (loaded.len(), loaded.head(), loaded.capacity(), loaded.dims()),
                (original.len(), original.head(), 7, dims())
            );
            assert_eq!(loaded.storage(), original.storage());
            let mut rng2 = rng.clone();
            let (mut a, mut b) = (SequenceBatch::new(dims(), 9), SequenceBatch::new(dims(), 9));
            for step in 0..6 {
                let rows = random_rows(1 + step % 3, &mut rng);
                let rows2 = random_rows(1 + step % 3, &mut rng2);
                assert_eq!(original.push(&rows).unwrap(), loaded.push(&rows2).unwrap());
                original.sample(9, &mut rng, &mut a).unwrap();
                loaded.sample(9, &mut rng2, &mut b).unwrap();
                for ((_, x, _), (_, y, _)) in a.fields().into_iter().zip(b.fields()) {
                    assert_eq!(bits(x), bits(y));
                }
            }
            assert_eq!(loaded.storage(), original.storage());
            assert_eq!((loaded.len(), loaded.head()), (original.len(), original.head()));
        }
        // An empty pool round-trips too.
        let empty = SequencePool::new(dims(), 3).unwrap();
        empty.save(&dir.join("empty")).unwrap();
        let back = SequencePool::load(&dir.join("empty")).unwrap();
        assert!(back.is_empty() && back.capacity() == 3);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A pool file written before the pools stored `r_{t−1}` (no `last_rewards` tensor) loads,
    /// every other field intact and the previous rewards zero; a file of the current layout
    /// with a `last_rewards` of the wrong shape is refused.
    #[test]
    fn a_pool_file_without_previous_rewards_loads_with_zeros() {
        let dir = tmp("seq-old");
        let mut rng = Rng::new(5);
        let mut pool = SequencePool::new(dims(), 6).unwrap();
        let mut rows = random_rows(4, &mut rng);
        rng.fill_normal(&mut rows.last_rewards);
        pool.push(&rows).unwrap();
        let write = |skip: &str, bad_rewards: bool, path: &Path| {
            let mut w = TensorFileWriter::new(SEQUENCE_POOL_KIND);
            for (name, values, row) in pool.store.fields() {
                if name == skip {
                    continue;
                }
                let per: usize = row.iter().product();
                if bad_rewards && name == "last_rewards" {
                    w.tensor(name, &[4, 2], &values[..8]);
                } else {
                    w.tensor(name, &with_rows(4, &row), &values[..4 * per]);
                }
            }
            for (k, v) in [("obs_dim", 2), ("act_dim", 1), ("horizon", 3), ("hidden", 4)] {
                w.meta(k, v.to_string());
            }
            w.meta("capacity", "6").meta("len", "4").meta("head", "4");
            w.write(path).unwrap();
        };
        write("last_rewards", false, &dir.join("old"));
        let old = SequencePool::load(&dir.join("old")).unwrap();
        let (o, p) = (old.storage(), pool.storage());
        assert!(o.last_rewards.iter().all(|&r| r == 0.0));
        assert!(p.last_rewards[..4 * 3].iter().any(|&r| r != 0.0));
        assert_eq!(
            (&o.observations, &o.rewards, &o.value_hidden),
            (&p.observations, &p.rewards, &p.value_hidden)
        );
        write("", true, &dir.join("bad"));
        let e = SequencePool::load(&dir.join("bad")).unwrap_err();
        assert!(e.to_string().contains("last_rewards"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn sequence_pool_refuses_damaged_and_foreign_files() {
        let dir = tmp("seq-bad");
        let mut pool = SequencePool::new(dims(), 5).unwrap();
        pool.push(&rows_with_tag(4, 0.0)).unwrap();
        let path = dir.join("pool");
        pool.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(dir.join("cut"), &bytes[..bytes.len() - 3]).unwrap();
        let e = SequencePool::load(&dir.join("cut")).unwrap_err();
        assert!(matches!(e, PoolError::File(_)) && e.to_string().contains("truncated"), "{e}");
        // A well-formed file whose shapes disagree with its dims (written by hand).
        let obs = vec![0.0f32; 4 * 3 * 5];
        let mut w = TensorFileWriter::new(SEQUENCE_POOL_KIND);
        w.tensor("observations", &[4, 3, 5], &obs)
            .meta("obs_dim", "2")
            .meta("act_dim", "1")
            .meta("horizon", "3")
            .meta("hidden", "4")
            .meta("capacity", "5")
            .meta("len", "4")
            .meta("head", "4");
        w.write(&dir.join("shape")).unwrap();
        let e = SequencePool::load(&dir.join("shape")).unwrap_err().to_string();
        assert!(e.contains("observations has shape [4, 3, 5], expected [4, 3, 2]"), "{e}");
        // An inconsistent cursor.
        w.meta("head", "1");
        w.write(&dir.join("cursor")).unwrap();
        let e = SequencePool::load(&dir.join("cursor")).unwrap_err().to_string();
        assert!(e.contains("inconsistent FIFO state: len 4, cursor 1"), "{e}");
        // An env-pool hidden-state file is not a sequence pool.
        let env = EnvPool::new(&toy(&[5, 2, 3]), dims()).unwrap();
        env.save_hidden(&dir.join("hidden")).unwrap();
        let e = SequencePool::load(&dir.join("hidden")).unwrap_err().to_string();
        assert!(e.contains("expected \"sequence_pool\""), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn env_pool_hidden_round_trip_and_mismatches() {
        let dir = tmp("env");
        let tr = toy(&[5, 2, 3]);
        let mut trained = EnvPool::new(&tr, dims()).unwrap();
        trained.refresh_hidden(Extractor::Policy, 2, &mut toy_encoder).unwrap();
        let mut neg = |x: &[f32], l: &[usize], b: usize, t: usize, out: &mut [f32]| {
            toy_encoder(x, l, b, t, out);
            out.iter_mut().for_each(|v| *v = -0.5 * *v + 0.25);
        };
        trained.refresh_hidden(Extractor::Value, 2, &mut neg).unwrap();
        let path = dir.join("hidden");
        trained.save_hidden(&path).unwrap();
        // A pool rebuilt from the dataset, then the saved states: identical to the original.
        let mut rebuilt = EnvPool::new(&tr, dims()).unwrap();
        assert_ne!(bits(&rebuilt.value_hidden), bits(&trained.value_hidden));
        rebuilt.load_hidden(&path).unwrap();
        assert_eq!(bits(&rebuilt.policy_hidden), bits(&trained.policy_hidden));
        assert_eq!(bits(&rebuilt.value_hidden), bits(&trained.value_hidden));
        assert_eq!(rebuilt.pool().storage(), trained.pool().storage());
        // Then sampling behaves exactly alike.
        let mut a = crate::pools::RolloutStarts::new(dims(), 50);
        let mut b = crate::pools::RolloutStarts::new(dims(), 50);
        trained.sample_starts(&mut Rng::new(4), &mut a).unwrap();
        rebuilt.sample_starts(&mut Rng::new(4), &mut b).unwrap();
        assert_eq!(a, b);
        // Another horizon over the same data is fine (hidden states are per step).
        let mut other_h = EnvPool::new(&tr, PoolDims { horizon: 2, ..dims() }).unwrap();
        other_h.load_hidden(&path).unwrap();
        assert_eq!(bits(&other_h.value_hidden), bits(&trained.value_hidden));
        // Other shapes or other data are refused and leave the pool untouched.
        let check = |pool: &mut EnvPool, want: &str| {
            let before = (pool.policy_hidden.clone(), pool.pool().storage().clone());
            let e = pool.load_hidden(&path).unwrap_err();
            assert!(matches!(e, PoolError::File(_)) && e.to_string().contains(want), "{e}");
            assert_eq!((pool.policy_hidden.clone(), pool.pool().storage().clone()), before);
        };
        check(&mut EnvPool::new(&tr, PoolDims { hidden: 5, ..dims() }).unwrap(), "hidden = 4");
        check(
            &mut EnvPool::new(&toy(&[5, 2, 4]), dims()).unwrap(),
            "steps = 10, this pool has steps = 11",
        );
        check(&mut EnvPool::new(&toy(&[5, 3, 2]), dims()).unwrap(), "hidden states of other data");
        // Not a hidden-state file.
        let mut seq = SequencePool::new(dims(), 2).unwrap();
        seq.push(&rows_with_tag(1, 0.0)).unwrap();
        seq.save(&dir.join("seq")).unwrap();
        let e = rebuilt.load_hidden(&dir.join("seq")).unwrap_err().to_string();
        assert!(e.contains("expected \"env_pool_hidden\""), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
