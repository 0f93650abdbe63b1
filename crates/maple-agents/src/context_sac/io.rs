//! Saving and loading: inference checkpoints and the full training state.

use super::ContextSac;
use super::ContextSacConfig;
use super::ContextSacError;
use super::STATE_KIND;
use maple_core::Rng;
use maple_core::tensor_file::TensorFile;
use maple_core::tensor_file::TensorFileWriter;
use maple_nn::Checkpoint;
use std::path::Path;

impl ContextSac {
    /// Networks, targets, `log_alpha`, the config (`context_sac_config` JSON) and the update
    /// count. Adam moments are not saved.
    pub fn checkpoint(&self) -> Checkpoint {
        let mut ck = Checkpoint::new();
        ck.insert_arena("policy.", &self.policy);
        ck.insert_arena("value.", &self.value);
        ck.insert_arena("target.", &self.target);
        ck.insert("log_alpha", &[1], &[self.log_alpha]);
        if let Some(v) = &self.vae {
            ck.insert_arena("vae_policy.", &v.policy.arena);
            ck.insert_arena("vae_value.", &v.value.arena);
        }
        ck.metadata.insert(
            "context_sac_config".into(),
            serde_json::to_string(&self.cfg).unwrap_or_default(),
        );
        ck.metadata.insert("updates".into(), self.updates.to_string());
        ck
    }

    /// Writes [`ContextSac::checkpoint`] atomically to `path` (safetensors).
    pub fn save(&self, path: &Path) -> Result<(), ContextSacError> {
        self.checkpoint().save(path).map_err(ContextSacError::from)
    }

    /// Loads an agent saved by [`ContextSac::save`] (fresh optimiser state).
    pub fn load(path: &Path) -> Result<Self, ContextSacError> {
        let ck = Checkpoint::load(path)?;
        let cfg: ContextSacConfig =
            crate::state::checkpoint_config(&ck, "context_sac_config", path).map_err(|reason| {
                ContextSacError::Config { field: "context_sac_config", reason }
            })?;
        let mut agent = ContextSac::new(cfg, &mut Rng::new(0))?;
        ck.load_arena("policy.", &mut agent.policy, path)?;
        ck.load_arena("value.", &mut agent.value, path)?;
        ck.load_arena("target.", &mut agent.target, path)?;
        if let Some(v) = agent.vae.as_mut() {
            ck.load_arena("vae_policy.", &mut v.policy.arena, path)?;
            ck.load_arena("vae_value.", &mut v.value.arena, path)?;
        }
        let (_, la) = ck.tensors.get("log_alpha").ok_or_else(|| ContextSacError::Config {
            field: "log_alpha",
            reason: format!("{} has no log_alpha tensor", path.display()),
        })?;
        agent.log_alpha = la[0];
        agent.updates = ck.metadata.get("updates").and_then(|u| u.parse().ok()).unwrap_or(0);
        Ok(agent)
    }

    /// Writes everything an [`update`](ContextSac::update) reads or writes into one file at
    /// `path` (atomically; [`maple_core::tensor_file`], kind [`STATE_KIND`]): the policy, value
    /// and target arenas (`policy.*`, `value.*`, `target.*`), `log_alpha`, the four Adam
    /// optimisers with their moments, step counts and hyper-parameters (`opt.extractor.*`,
    /// `opt.actor.*`, `opt.value.*`, `opt.alpha.*`), the update count (`updates`) and the
    /// config (`context_sac_config`, JSON). [`ContextSac::load_state`] then continues bitwise
    /// as if never interrupted, given the same batches and generator stream. The caller's
    /// generator is not part of the agent: save its state separately.
    pub fn save_state(&self, path: &Path) -> Result<(), ContextSacError> {
        let mut w = TensorFileWriter::new(STATE_KIND);
        crate::state::put_arena(&mut w, "policy.", &self.policy);
        crate::state::put_arena(&mut w, "value.", &self.value);
        crate::state::put_arena(&mut w, "target.", &self.target);
        w.tensor("log_alpha", &[1], std::slice::from_ref(&self.log_alpha));
        crate::state::put_adam(&mut w, "opt.extractor.", &self.extractor_opt);
        crate::state::put_adam(&mut w, "opt.actor.", &self.actor_opt);
        crate::state::put_adam(&mut w, "opt.value.", &self.value_opt);
        crate::state::put_adam(&mut w, "opt.alpha.", &self.alpha_opt);
        if let Some(v) = &self.vae {
            crate::state::put_arena(&mut w, "vae_policy.", &v.policy.arena);
            crate::state::put_arena(&mut w, "vae_value.", &v.value.arena);
            crate::state::put_adam(&mut w, "opt.vae_policy.", &v.policy.opt);
            crate::state::put_adam(&mut w, "opt.vae_value.", &v.value.opt);
        }
        crate::state::put_config(&mut w, "context_sac_config", &self.cfg).map_err(|e| {
            ContextSacError::Config { field: "context_sac_config", reason: e.to_string() }
        })?;
        w.meta("updates", self.updates.to_string());
        Ok(w.write(path)?)
    }

    /// Restores an agent written by [`ContextSac::save_state`]. A damaged or truncated file, a
    /// file of another kind (a plain-SAC state, an inference checkpoint from
    /// [`ContextSac::save`]) or one whose tensors do not fit its config is an error.
    pub fn load_state(path: &Path) -> Result<Self, ContextSacError> {
        let mut f = TensorFile::open(path)?;
        f.expect_kind(STATE_KIND)?;
        let cfg: ContextSacConfig = crate::state::get_config(&f, "context_sac_config")?;
        let mut agent = ContextSac::new(cfg, &mut Rng::new(0))?;
        crate::state::get_arena(&mut f, "policy.", &mut agent.policy)?;
        crate::state::get_arena(&mut f, "value.", &mut agent.value)?;
        crate::state::get_arena(&mut f, "target.", &mut agent.target)?;
        f.read_into("log_alpha", &[1], std::slice::from_mut(&mut agent.log_alpha))?;
        crate::state::get_adam(&mut f, "opt.extractor.", &mut agent.extractor_opt)?;
        crate::state::get_adam(&mut f, "opt.actor.", &mut agent.actor_opt)?;
        crate::state::get_adam(&mut f, "opt.value.", &mut agent.value_opt)?;
        crate::state::get_adam(&mut f, "opt.alpha.", &mut agent.alpha_opt)?;
        if let Some(v) = agent.vae.as_mut() {
            crate::state::get_arena(&mut f, "vae_policy.", &mut v.policy.arena)?;
            crate::state::get_arena(&mut f, "vae_value.", &mut v.value.arena)?;
            crate::state::get_adam(&mut f, "opt.vae_policy.", &mut v.policy.opt)?;
            crate::state::get_adam(&mut f, "opt.vae_value.", &mut v.value.opt)?;
        }
        agent.updates = f.parse("updates")?;
        Ok(agent)
    }
}
