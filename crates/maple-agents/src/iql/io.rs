//! Saving and loading an [`Iql`]: inference checkpoints and the full training state.

use std::path::Path;

use maple_core::Rng;
use maple_core::tensor_file::{TensorFile, TensorFileWriter};
use maple_nn::Checkpoint;

use super::{Iql, IqlConfig, IqlError, STATE_KIND};
use crate::state;

impl Iql {
    /// The networks: the actor (`actor.fc{i}.*` and the raw `actor.log_std`), the value
    /// network (`value.fc{i}.*`), both critics and their targets (`critic{1,2}.q.*`,
    /// `target{1,2}.q.*`), with the config as JSON metadata (`iql_config`) and `updates`.
    /// Adam moments are not saved ([`Iql::save_state`] has them).
    pub fn checkpoint(&self) -> Checkpoint {
        let mut ck = Checkpoint::new();
        ck.insert_arena("", &self.actor);
        ck.insert_arena("", &self.value);
        for (j, c) in self.critics.iter().enumerate() {
            ck.insert_arena(&format!("critic{}.", j + 1), &c.arena);
            ck.insert_arena(&format!("target{}.", j + 1), &c.target);
        }
        ck.metadata
            .insert("iql_config".into(), serde_json::to_string(&self.cfg).unwrap_or_default());
        ck.metadata.insert("updates".into(), self.updates.to_string());
        ck
    }

    /// Writes [`Iql::checkpoint`] atomically to `path` (safetensors).
    pub fn save(&self, path: &Path) -> Result<(), IqlError> {
        self.checkpoint().save(path).map_err(IqlError::from)
    }

    /// Loads an agent saved by [`Iql::save`] (fresh optimiser state).
    pub fn load(path: &Path) -> Result<Self, IqlError> {
        Self::from_checkpoint(&Checkpoint::load(path)?, path)
    }

    /// Builds an agent from an in-memory [`Iql::checkpoint`] (fresh optimiser state); `path`
    /// names the checkpoint's origin in errors.
    pub fn from_checkpoint(ck: &Checkpoint, path: &Path) -> Result<Self, IqlError> {
        let cfg: IqlConfig = state::checkpoint_config(ck, "iql_config", path)
            .map_err(|reason| IqlError::Config { field: "iql_config", reason })?;
        let mut iql = Iql::new(cfg, &mut Rng::new(0))?;
        ck.load_arena("", &mut iql.actor, path)?;
        ck.load_arena("", &mut iql.value, path)?;
        for (j, c) in iql.critics.iter_mut().enumerate() {
            ck.load_arena(&format!("critic{}.", j + 1), &mut c.arena, path)?;
            ck.load_arena(&format!("target{}.", j + 1), &mut c.target, path)?;
        }
        iql.updates = ck.metadata.get("updates").and_then(|u| u.parse().ok()).unwrap_or(0);
        Ok(iql)
    }

    /// Writes everything an [`update`](Iql::update) reads or writes into one file at `path`
    /// (atomically; [`maple_core::tensor_file`], kind [`STATE_KIND`]): the actor (`actor.*`,
    /// `log_std` included), the value network (`value.*`), both critics and their targets
    /// (`critic{1,2}.*`, `target{1,2}.*`), the four Adam optimisers with moments, step counts
    /// and hyper-parameters (`opt.actor.*`, `opt.value.*`, `opt.critic{1,2}.*`), the update
    /// count (`updates`, which also sets the actor's cosine lr) and the config (`iql_config`,
    /// JSON). [`Iql::load_state`] then continues bitwise.
    pub fn save_state(&self, path: &Path) -> Result<(), IqlError> {
        let mut w = TensorFileWriter::new(STATE_KIND);
        state::put_arena(&mut w, "", &self.actor);
        state::put_adam(&mut w, "opt.actor.", &self.actor_opt);
        state::put_arena(&mut w, "", &self.value);
        state::put_adam(&mut w, "opt.value.", &self.value_opt);
        for (j, c) in self.critics.iter().enumerate() {
            state::put_arena(&mut w, &format!("critic{}.", j + 1), &c.arena);
            state::put_arena(&mut w, &format!("target{}.", j + 1), &c.target);
            state::put_adam(&mut w, &format!("opt.critic{}.", j + 1), &c.opt);
        }
        state::put_config(&mut w, "iql_config", &self.cfg)
            .map_err(|e| IqlError::Config { field: "iql_config", reason: e.to_string() })?;
        w.meta("updates", self.updates.to_string());
        Ok(w.write(path)?)
    }

    /// Restores an agent written by [`Iql::save_state`]. A damaged or truncated file, a file of
    /// another kind (another agent's state, an inference checkpoint from [`Iql::save`]) or one
    /// whose tensors do not fit its config is an error.
    pub fn load_state(path: &Path) -> Result<Self, IqlError> {
        let mut f = TensorFile::open(path)?;
        f.expect_kind(STATE_KIND)?;
        let cfg: IqlConfig = state::get_config(&f, "iql_config")?;
        let mut iql = Iql::new(cfg, &mut Rng::new(0))?;
        state::get_arena(&mut f, "", &mut iql.actor)?;
        state::get_adam(&mut f, "opt.actor.", &mut iql.actor_opt)?;
        state::get_arena(&mut f, "", &mut iql.value)?;
        state::get_adam(&mut f, "opt.value.", &mut iql.value_opt)?;
        for (j, c) in iql.critics.iter_mut().enumerate() {
            state::get_arena(&mut f, &format!("critic{}.", j + 1), &mut c.arena)?;
            state::get_arena(&mut f, &format!("target{}.", j + 1), &mut c.target)?;
            state::get_adam(&mut f, &format!("opt.critic{}.", j + 1), &mut c.opt)?;
        }
        iql.updates = f.parse("updates")?;
        Ok(iql)
    }
}
