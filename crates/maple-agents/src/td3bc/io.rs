//! Saving and loading a [`Td3Bc`]: inference checkpoints and the full training state.

use std::path::Path;

use maple_core::Rng;
use maple_core::tensor_file::{TensorFile, TensorFileWriter};
use maple_nn::{Checkpoint, NnError};

use super::{ObsNormalizer, STATE_KIND, Td3Bc, Td3BcConfig, Td3BcError};
use crate::state::{get_adam, get_arena, get_config, put_adam, put_arena, put_config};

/// The checkpoint / state key of the config JSON.
const CONFIG_KEY: &str = "td3bc_config";

impl Td3Bc {
    /// Everything needed to act and to resume training's networks: the actor (`actor.*`), the
    /// normaliser (`obs_mean`, `obs_std`, `[S]`), both critics and their targets
    /// (`critic{1,2}.*`, `target{1,2}.*`), the target actor (`actor_target.actor.*`), and as
    /// metadata the config JSON (`td3bc_config`) and `updates`. Adam moments are not saved.
    pub fn checkpoint(&self) -> Checkpoint {
        let s = self.cfg.obs_dim;
        let mut ck = Checkpoint::new();
        ck.insert_arena("", &self.actor);
        ck.insert("obs_mean", &[s], &self.normalizer.mean);
        ck.insert("obs_std", &[s], &self.normalizer.std);
        for (j, c) in self.critics.iter().enumerate() {
            ck.insert_arena(&format!("critic{}.", j + 1), &c.arena);
            ck.insert_arena(&format!("target{}.", j + 1), &c.target);
        }
        ck.insert_arena("actor_target.", &self.actor_target);
        ck.metadata.insert(CONFIG_KEY.into(), serde_json::to_string(&self.cfg).unwrap_or_default());
        ck.metadata.insert("updates".into(), self.updates.to_string());
        ck
    }

    /// Writes [`Td3Bc::checkpoint`] atomically to `path` (safetensors).
    pub fn save(&self, path: &Path) -> Result<(), Td3BcError> {
        self.checkpoint().save(path).map_err(Td3BcError::from)
    }

    /// Loads an agent saved by [`Td3Bc::save`] (fresh optimiser state).
    pub fn load(path: &Path) -> Result<Self, Td3BcError> {
        Self::from_checkpoint(&Checkpoint::load(path)?, path)
    }

    /// Builds an agent from an in-memory [`Td3Bc::checkpoint`] (fresh optimiser state); `path`
    /// names the checkpoint's origin in errors.
    pub fn from_checkpoint(ck: &Checkpoint, path: &Path) -> Result<Self, Td3BcError> {
        let cfg: Td3BcConfig = crate::state::checkpoint_config(ck, CONFIG_KEY, path)
            .map_err(|reason| Td3BcError::Config { field: "td3bc_config", reason })?;
        let s = cfg.obs_dim;
        let vector = |name: &str| -> Result<Vec<f32>, NnError> {
            let format = |reason: String| NnError::Format { path: path.to_path_buf(), reason };
            match ck.tensors.get(name) {
                Some((shape, v)) if *shape == [s] => Ok(v.clone()),
                Some((shape, _)) => {
                    Err(format(format!("tensor {name}: expected [{s}], found {shape:?}")))
                }
                None => Err(format(format!("missing tensor {name}"))),
            }
        };
        let normalizer = ObsNormalizer { mean: vector("obs_mean")?, std: vector("obs_std")? };
        let mut agent = Td3Bc::new(cfg, normalizer, &mut Rng::new(0))?;
        ck.load_arena("", &mut agent.actor, path)?;
        for (j, c) in agent.critics.iter_mut().enumerate() {
            ck.load_arena(&format!("critic{}.", j + 1), &mut c.arena, path)?;
            ck.load_arena(&format!("target{}.", j + 1), &mut c.target, path)?;
        }
        ck.load_arena("actor_target.", &mut agent.actor_target, path)?;
        agent.updates = ck.metadata.get("updates").and_then(|u| u.parse().ok()).unwrap_or(0);
        Ok(agent)
    }

    /// Writes everything an [`update`](Td3Bc::update) reads or writes into one file at `path`
    /// (atomically; [`maple_core::tensor_file`], kind [`STATE_KIND`]): the actor (`actor.*`) and
    /// target actor (`actor_target.actor.*`), both critics and their targets (`critic{1,2}.*`,
    /// `target{1,2}.*`), the normaliser (`obs_mean`, `obs_std`), the three Adam optimisers with
    /// moments, step counts and hyper-parameters (`opt.actor.*`, `opt.critic{1,2}.*`), the
    /// update count (`updates`, which sets the phase of `policy_freq`) and the config
    /// (`td3bc_config`, JSON). [`Td3Bc::load_state`] then continues bitwise. The caller's
    /// generator is not part of the agent: save its state separately.
    pub fn save_state(&self, path: &Path) -> Result<(), Td3BcError> {
        let s = self.cfg.obs_dim;
        let mut w = TensorFileWriter::new(STATE_KIND);
        put_arena(&mut w, "", &self.actor);
        put_arena(&mut w, "actor_target.", &self.actor_target);
        put_adam(&mut w, "opt.actor.", &self.actor_opt);
        for (j, c) in self.critics.iter().enumerate() {
            put_arena(&mut w, &format!("critic{}.", j + 1), &c.arena);
            put_arena(&mut w, &format!("target{}.", j + 1), &c.target);
            put_adam(&mut w, &format!("opt.critic{}.", j + 1), &c.opt);
        }
        w.tensor("obs_mean", &[s], &self.normalizer.mean);
        w.tensor("obs_std", &[s], &self.normalizer.std);
        put_config(&mut w, CONFIG_KEY, &self.cfg)
            .map_err(|e| Td3BcError::Config { field: "td3bc_config", reason: e.to_string() })?;
        w.meta("updates", self.updates.to_string());
        Ok(w.write(path)?)
    }

    /// Restores an agent written by [`Td3Bc::save_state`]. A damaged or truncated file, a file
    /// of another kind (a SAC state, an inference checkpoint from [`Td3Bc::save`]) or one whose
    /// tensors do not fit its config is an error.
    pub fn load_state(path: &Path) -> Result<Self, Td3BcError> {
        let mut f = TensorFile::open(path)?;
        f.expect_kind(STATE_KIND)?;
        let cfg: Td3BcConfig = get_config(&f, CONFIG_KEY)?;
        let s = cfg.obs_dim;
        let mut normalizer = ObsNormalizer::identity(s);
        f.read_into("obs_mean", &[s], &mut normalizer.mean)?;
        f.read_into("obs_std", &[s], &mut normalizer.std)?;
        let mut agent = Td3Bc::new(cfg, normalizer, &mut Rng::new(0))?;
        get_arena(&mut f, "", &mut agent.actor)?;
        get_arena(&mut f, "actor_target.", &mut agent.actor_target)?;
        get_adam(&mut f, "opt.actor.", &mut agent.actor_opt)?;
        for (j, c) in agent.critics.iter_mut().enumerate() {
            get_arena(&mut f, &format!("critic{}.", j + 1), &mut c.arena)?;
            get_arena(&mut f, &format!("target{}.", j + 1), &mut c.target)?;
            get_adam(&mut f, &format!("opt.critic{}.", j + 1), &mut c.opt)?;
        }
        agent.updates = f.parse("updates")?;
        Ok(agent)
    }
}
