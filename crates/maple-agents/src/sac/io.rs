//! Saving and loading a [`Sac`]: inference checkpoints and the full training state.

use std::path::Path;

use maple_core::Rng;
use maple_core::tensor_file::{TensorFile, TensorFileWriter};
use maple_nn::Checkpoint;

use super::{STATE_KIND, Sac, SacConfig, SacError};

impl Sac {
    /// `log α′` of CQL's Lagrange form, when [`SacConfig::conservative`] has one.
    fn lagrange_log_alpha_prime(&self) -> Option<f32> {
        let lagrange = self.cfg.conservative.as_ref().is_some_and(|c| c.lagrange.is_some());
        self.conservative.as_ref().filter(|_| lagrange).map(|c| c.log_alpha_prime)
    }

    /// Everything needed to act and to resume training's networks: actor, critics, targets,
    /// `log_alpha` (and `log_alpha_prime` with CQL's Lagrange form), and the config as JSON
    /// metadata (`sac_config`). Adam moments are not saved.
    pub fn checkpoint(&self) -> Checkpoint {
        let mut ck = Checkpoint::new();
        ck.insert_arena("", &self.actor);
        for (j, c) in self.critics.iter().enumerate() {
            ck.insert_arena(&format!("critic{}.", j + 1), &c.arena);
            ck.insert_arena(&format!("target{}.", j + 1), &c.target);
        }
        ck.insert("log_alpha", &[1], &[self.log_alpha]);
        if let Some(log_alpha_prime) = self.lagrange_log_alpha_prime() {
            ck.insert("log_alpha_prime", &[1], &[log_alpha_prime]);
        }
        ck.metadata
            .insert("sac_config".into(), serde_json::to_string(&self.cfg).unwrap_or_default());
        ck.metadata.insert("updates".into(), self.updates.to_string());
        ck
    }

    /// Writes [`Sac::checkpoint`] atomically to `path` (safetensors).
    pub fn save(&self, path: &Path) -> Result<(), SacError> {
        self.checkpoint().save(path).map_err(SacError::from)
    }

    /// Loads an agent saved by [`Sac::save`] (fresh optimiser state).
    pub fn load(path: &Path) -> Result<Self, SacError> {
        Self::from_checkpoint(&Checkpoint::load(path)?, path)
    }

    /// Builds an agent from an in-memory [`Sac::checkpoint`] (fresh optimiser state); `path`
    /// names the checkpoint's origin in errors.
    pub fn from_checkpoint(ck: &Checkpoint, path: &Path) -> Result<Self, SacError> {
        let cfg: SacConfig = crate::state::checkpoint_config(ck, "sac_config", path)
            .map_err(|reason| SacError::Config { field: "sac_config", reason })?;
        let mut sac = Sac::new(cfg, &mut Rng::new(0))?;
        ck.load_arena("", &mut sac.actor, path)?;
        for (j, c) in sac.critics.iter_mut().enumerate() {
            ck.load_arena(&format!("critic{}.", j + 1), &mut c.arena, path)?;
            ck.load_arena(&format!("target{}.", j + 1), &mut c.target, path)?;
        }
        if let Some((_, v)) = ck.tensors.get("log_alpha") {
            sac.log_alpha = v[0];
        }
        if let (Some((_, v)), Some(c)) = (ck.tensors.get("log_alpha_prime"), &mut sac.conservative)
            && sac.cfg.conservative.as_ref().is_some_and(|c| c.lagrange.is_some())
        {
            c.log_alpha_prime = v[0];
        }
        sac.updates = ck.metadata.get("updates").and_then(|u| u.parse().ok()).unwrap_or(0);
        Ok(sac)
    }

    /// Writes everything an [`update`](Sac::update) reads or writes into one file at `path`
    /// (atomically; [`maple_core::tensor_file`], kind [`STATE_KIND`]): the actor (`actor.*`),
    /// both critics and their targets (`critic{1,2}.*`, `target{1,2}.*`), `log_alpha`, the four
    /// Adam optimisers with moments, step counts and hyper-parameters (`opt.actor.*`,
    /// `opt.critic{1,2}.*`, `opt.alpha.*`), with CQL's Lagrange form `log_alpha_prime` and its
    /// Adam (`opt.alpha_prime.*`), the update count (`updates`) and the config (`sac_config`,
    /// JSON). [`Sac::load_state`] then continues bitwise. The caller's generator
    /// is not part of the agent: save its state separately.
    pub fn save_state(&self, path: &Path) -> Result<(), SacError> {
        let mut w = TensorFileWriter::new(STATE_KIND);
        crate::state::put_arena(&mut w, "", &self.actor);
        crate::state::put_adam(&mut w, "opt.actor.", &self.actor_opt);
        for (j, c) in self.critics.iter().enumerate() {
            crate::state::put_arena(&mut w, &format!("critic{}.", j + 1), &c.arena);
            crate::state::put_arena(&mut w, &format!("target{}.", j + 1), &c.target);
            crate::state::put_adam(&mut w, &format!("opt.critic{}.", j + 1), &c.opt);
        }
        w.tensor("log_alpha", &[1], std::slice::from_ref(&self.log_alpha));
        crate::state::put_adam(&mut w, "opt.alpha.", &self.alpha_opt);
        if let (Some(_), Some(c)) = (self.lagrange_log_alpha_prime(), &self.conservative) {
            w.tensor("log_alpha_prime", &[1], std::slice::from_ref(&c.log_alpha_prime));
            crate::state::put_adam(&mut w, "opt.alpha_prime.", &c.alpha_prime_opt);
        }
        crate::state::put_config(&mut w, "sac_config", &self.cfg)
            .map_err(|e| SacError::Config { field: "sac_config", reason: e.to_string() })?;
        w.meta("updates", self.updates.to_string());
        Ok(w.write(path)?)
    }

    /// Restores an agent written by [`Sac::save_state`]. A damaged or truncated file, a file of
    /// another kind (a context-SAC state, an inference checkpoint from [`Sac::save`]) or one
    /// whose tensors do not fit its config is an error.
    pub fn load_state(path: &Path) -> Result<Self, SacError> {
        let mut f = TensorFile::open(path)?;
        f.expect_kind(STATE_KIND)?;
        let cfg: SacConfig = crate::state::get_config(&f, "sac_config")?;
        let mut sac = Sac::new(cfg, &mut Rng::new(0))?;
        crate::state::get_arena(&mut f, "", &mut sac.actor)?;
        crate::state::get_adam(&mut f, "opt.actor.", &mut sac.actor_opt)?;
        for (j, c) in sac.critics.iter_mut().enumerate() {
            crate::state::get_arena(&mut f, &format!("critic{}.", j + 1), &mut c.arena)?;
            crate::state::get_arena(&mut f, &format!("target{}.", j + 1), &mut c.target)?;
            crate::state::get_adam(&mut f, &format!("opt.critic{}.", j + 1), &mut c.opt)?;
        }
        f.read_into("log_alpha", &[1], std::slice::from_mut(&mut sac.log_alpha))?;
        crate::state::get_adam(&mut f, "opt.alpha.", &mut sac.alpha_opt)?;
        let lagrange = sac.lagrange_log_alpha_prime().is_some();
        if let (true, Some(c)) = (lagrange, &mut sac.conservative) {
            f.read_into("log_alpha_prime", &[1], std::slice::from_mut(&mut c.log_alpha_prime))?;
            crate::state::get_adam(&mut f, "opt.alpha_prime.", &mut c.alpha_prime_opt)?;
        }
        sac.updates = f.parse("updates")?;
        Ok(sac)
    }
}
