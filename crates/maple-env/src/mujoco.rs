//! MuJoCo locomotion tasks — Hopper, HalfCheetah, Walker2d — with Gymnasium 1.4.0's `-v4`
//! semantics (the D4RL-era gym semantics) by default and `-v5` as an option.
//!
//! Simulation is real MuJoCo 3.17.0 through `mujoco-rs`, with Gymnasium's own model XMLs
//! (installed by `scripts/setup_mujoco.sh`). Given the same start state and actions, stepping
//! here is bitwise equal to Gymnasium's (`tests/gymnasium_equivalence.rs`), because the call order
//! is the same: `mj_resetData`, set qpos/qvel, `mj_forward`; then per action `ctrl = action`
//! (f32 widened to f64) and `mj_step` × frame skip. Every reward term is computed in f64 in
//! Gymnasium's order.
//!
//! | | Hopper | HalfCheetah | Walker2d |
//! |---|---|---|---|
//! | obs | `qpos[1:] ++ clip(qvel, ±10)` | `qpos[1:] ++ qvel` | `qpos[1:] ++ clip(qvel, ±10)` |
//! | reward | x_vel + 1 − 1e-3·Σa² | x_vel − 0.1·Σa² | x_vel + 1 − 1e-3·Σa² |
//! | healthy | z > 0.7, \|θ\| < 0.2, `qpos[2:] ++ qvel` in (−100, 100) | always | 0.8 < z < 2, −1 < θ < 1 |
//! | reset noise | U(±0.005) on qpos, qvel | U(±0.1) on qpos, 0.1·N(0,1) on qvel | U(±0.005) |
//!
//! v5 differences: the healthy reward is 0 on the step that terminates, and Walker2d uses
//! `walker2d_v5.xml` (changed foot friction). Episodes truncate after 1000 steps.
//!
//! Random draws for the reset noise come from [`maple_core::Rng`] (uniform in f64; the
//! HalfCheetah velocity noise is an f32 standard normal widened to f64), so the start-state
//! *distribution* is Gymnasium's while the exact numbers differ from NumPy's generator.
//!
//! ```no_run
//! use maple_core::Rng;
//! use maple_env::mujoco::{MujocoConfig, MujocoEnv, Task};
//! use maple_env::{Action, Env};
//!
//! let mut env = MujocoEnv::new(MujocoConfig::new(Task::Hopper)).unwrap();
//! let mut rng = Rng::new(0);
//! let obs = env.reset(&mut rng);
//! assert_eq!(obs.len(), 11);
//! let s = env.step(Action::Continuous(&[0.0, 0.0, 0.0])).unwrap();
//! assert!(s.reward > 0.9);
//! ```

use std::path::{Path, PathBuf};
use std::sync::{Arc, Once};

use maple_core::Rng;
use mujoco_rs::prelude::{MjData, MjModel};
use rayon::prelude::*;

pub use crate::mujoco_config::{MujocoConfig, Perturbation};
pub use crate::task::{Task, Version};
use crate::{Action, Env, EnvError, Space, StepResult};

/// Errors building a MuJoCo environment.
#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    /// The model XML is missing.
    #[error(
        "MuJoCo model file {path} not found: run scripts/setup_mujoco.sh (or set MAPLE_MUJOCO_ASSETS)"
    )]
    MissingAsset {
        /// Where it was looked for.
        path: PathBuf,
    },
    /// MuJoCo could not compile the model.
    #[error("MuJoCo could not load {path}: {message}")]
    Load {
        /// The XML.
        path: PathBuf,
        /// MuJoCo's message.
        message: String,
    },
    /// A perturbation scale is not a positive finite number.
    #[error("perturbation scale {name} = {value} must be positive and finite")]
    BadPerturbation {
        /// Which scale.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A state of the wrong length was given to [`MujocoEnv::set_state`].
    #[error("state has qpos length {qpos} and qvel length {qvel}, the model needs {nq} and {nv}")]
    StateShape {
        /// Given qpos length.
        qpos: usize,
        /// Given qvel length.
        qvel: usize,
        /// Model nq.
        nq: usize,
        /// Model nv.
        nv: usize,
    },
}

/// Where the model XMLs are looked for: `$MAPLE_MUJOCO_ASSETS` if set, else the repository's
/// `third_party/mujoco/assets` (as installed by `scripts/setup_mujoco.sh`).
pub fn default_assets_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("MAPLE_MUJOCO_ASSETS") {
        return PathBuf::from(dir);
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../third_party/mujoco/assets")
}

static LOG_HOOK: Once = Once::new();

/// Routes MuJoCo's messages to the `log` crate instead of `MUJOCO_LOG.TXT` in the working
/// directory. Called before the first model load; idempotent.
fn install_log_hook() {
    LOG_HOOK.call_once(|| {
        // SAFETY: `Once` makes this the only call, and it runs before this crate loads any model
        // or steps any simulation; the hook itself is thread-safe (mujoco-rs guards it).
        unsafe { mujoco_rs::prelude::install_logging_hook() };
    });
}

/// Loads a task's model and applies a perturbation. Shared by every env of a [`VecEnv`].
pub fn load_model(cfg: &MujocoConfig) -> Result<Arc<MjModel>, MujocoError> {
    install_log_hook();
    let p = cfg.perturbation;
    for (name, value) in [("gravity", p.gravity), ("friction", p.friction), ("mass", p.mass)] {
        if !(value.is_finite() && value > 0.0) {
            return Err(MujocoError::BadPerturbation { name, value });
        }
    }
    let dir = cfg.assets_dir.clone().unwrap_or_else(default_assets_dir);
    let path = dir.join(cfg.task.xml_file(cfg.version));
    if !path.is_file() {
        return Err(MujocoError::MissingAsset { path });
    }
    let mut model = MjModel::from_xml(&path)
        .map_err(|e| MujocoError::Load { path: path.clone(), message: e.to_string() })?;
    if !p.is_identity() {
        // SAFETY: the model is exclusively owned here and not yet shared with any MjData; the
        // edited fields are plain numeric arrays whose lengths come from the model itself.
        unsafe {
            let m = model.ffi_mut();
            for g in m.opt.gravity.iter_mut() {
                *g *= p.gravity;
            }
            let ngeom = m.ngeom as usize;
            for v in std::slice::from_raw_parts_mut(m.geom_friction, 3 * ngeom) {
                *v *= p.friction;
            }
            let nbody = m.nbody as usize;
            for v in std::slice::from_raw_parts_mut(m.body_mass, nbody) {
                *v *= p.mass;
            }
            for v in std::slice::from_raw_parts_mut(m.body_inertia, 3 * nbody) {
                *v *= p.mass;
            }
        }
    }
    Ok(Arc::new(model))
}

/// One locomotion environment.
pub struct MujocoEnv {
    cfg: MujocoConfig,
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    dt: f64,
    steps: usize,
    live: bool,
}

impl std::fmt::Debug for MujocoEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MujocoEnv").field("cfg", &self.cfg).field("steps", &self.steps).finish()
    }
}

impl MujocoEnv {
    /// Loads the model and allocates the simulation state. The environment must be
    /// [`Env::reset`] (or [`MujocoEnv::set_state`]) before stepping.
    pub fn new(cfg: MujocoConfig) -> Result<Self, MujocoError> {
        let model = load_model(&cfg)?;
        Ok(Self::with_model(cfg, model))
    }

    /// Builds an environment on an already loaded (possibly shared) model, which must come from
    /// [`load_model`] with the same `cfg`.
    pub fn with_model(cfg: MujocoConfig, model: Arc<MjModel>) -> Self {
        let data = MjData::new(model.clone());
        // Gymnasium's `init_qpos` / `init_qvel` are the freshly made data's qpos / qvel.
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        let dt = model.opt().timestep * cfg.task.frame_skip() as f64;
        MujocoEnv { cfg, model, data, init_qpos, init_qvel, dt, steps: 0, live: false }
    }

    /// The configuration.
    pub fn config(&self) -> &MujocoConfig {
        &self.cfg
    }

    /// The task.
    pub fn task(&self) -> Task {
        self.cfg.task
    }

    /// The shared model.
    pub fn model(&self) -> &Arc<MjModel> {
        &self.model
    }

    /// Environment time step, `timestep × frame_skip` (0.008 s, 0.05 s, 0.008 s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Generalised positions `[nq]`.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// Generalised velocities `[nv]`.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Steps taken in the current episode.
    pub fn elapsed_steps(&self) -> usize {
        self.steps
    }

    /// Starts an episode from an exact state: `mj_resetData`, set qpos and qvel, `mj_forward`
    /// (Gymnasium's `reset` + `set_state`). Returns the observation.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f32>, MujocoError> {
        let (nq, nv) = (self.init_qpos.len(), self.init_qvel.len());
        if qpos.len() != nq || qvel.len() != nv {
            return Err(MujocoError::StateShape { qpos: qpos.len(), qvel: qvel.len(), nq, nv });
        }
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.steps = 0;
        self.live = true;
        Ok(self.observation())
    }

    /// The current observation (see the module table), cast to f32.
    pub fn observation(&self) -> Vec<f32> {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let clip = !matches!(self.cfg.task, Task::HalfCheetah);
        let mut obs = Vec::with_capacity(self.cfg.task.obs_dim());
        obs.extend(qpos[1..].iter().map(|&x| x as f32));
        obs.extend(qvel.iter().map(|&v| if clip { v.clamp(-10.0, 10.0) } else { v } as f32));
        obs
    }

    /// Gymnasium's `is_healthy` on the current state.
    pub fn is_healthy(&self) -> bool {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let (z, angle) = (qpos[1], qpos[2]);
        match self.cfg.task {
            Task::Hopper => {
                let state_ok = qpos[2..].iter().chain(qvel).all(|&x| -100.0 < x && x < 100.0);
                state_ok && 0.7 < z && -0.2 < angle && angle < 0.2
            }
            Task::HalfCheetah => true,
            Task::Walker2d => 0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0,
        }
    }

    /// Applies a continuous action (no space check; [`Env::step`] checks). The action is not
    /// clipped, as in Gymnasium (MuJoCo clamps ctrl to the actuators' ctrlrange itself) and the
    /// control cost uses the raw action.
    pub fn step_raw(&mut self, action: &[f32]) -> StepResult {
        let task = self.cfg.task;
        let x_before = self.data.qpos()[0];
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = f64::from(a);
        }
        for _ in 0..task.frame_skip() {
            self.data.step();
        }
        let x_after = self.data.qpos()[0];
        let x_velocity = (x_after - x_before) / self.dt;
        // np.sum(np.square(action)) sums sequentially for these short vectors.
        let mut sq = 0.0f64;
        for &a in action {
            let a = f64::from(a);
            sq += a * a;
        }
        let ctrl_cost = task.ctrl_cost_weight() * sq;
        let forward_reward = x_velocity; // forward_reward_weight = 1.0
        let healthy = self.is_healthy();
        let (reward, terminated) = match task {
            Task::HalfCheetah => (forward_reward - ctrl_cost, false),
            Task::Hopper | Task::Walker2d => {
                let healthy_reward = match self.cfg.version {
                    Version::V4 => 1.0,
                    Version::V5 => {
                        if healthy {
                            1.0
                        } else {
                            0.0
                        }
                    }
                };
                (forward_reward + healthy_reward - ctrl_cost, !healthy)
            }
        };
        self.steps += 1;
        let truncated = !terminated && self.steps >= self.cfg.max_episode_steps;
        if terminated || truncated {
            self.live = false;
        }
        StepResult { obs: self.observation(), reward, terminated, truncated }
    }
}

impl Env for MujocoEnv {
    fn observation_space(&self) -> Space {
        let n = self.cfg.task.obs_dim();
        Space::Box { low: vec![f32::NEG_INFINITY; n], high: vec![f32::INFINITY; n] }
    }

    fn action_space(&self) -> Space {
        let n = self.cfg.task.act_dim();
        Space::Box { low: vec![-1.0; n], high: vec![1.0; n] }
    }

    fn reset(&mut self, rng: &mut Rng) -> Vec<f32> {
        let mut qpos = self.init_qpos.clone();
        let mut qvel = self.init_qvel.clone();
        match self.cfg.task {
            Task::HalfCheetah => {
                for q in &mut qpos {
                    *q += uniform(rng, 0.1);
                }
                for v in &mut qvel {
                    *v += 0.1 * f64::from(rng.normal());
                }
            }
            Task::Hopper | Task::Walker2d => {
                for q in &mut qpos {
                    *q += uniform(rng, 5e-3);
                }
                for v in &mut qvel {
                    *v += uniform(rng, 5e-3);
                }
            }
        }
        // Lengths come from the model itself, so set_state cannot fail here.
        self.set_state(&qpos, &qvel).unwrap_or_default()
    }

    fn step(&mut self, action: Action<'_>) -> Result<StepResult, EnvError> {
        if !self.live {
            return Err(EnvError::NeedsReset);
        }
        match action {
            Action::Continuous(a) if a.len() == self.cfg.task.act_dim() => Ok(self.step_raw(a)),
            _ => Err(EnvError::InvalidAction {
                action: action.to_string(),
                space: self.action_space().to_string(),
            }),
        }
    }
}

/// `U(−scale, scale)` in f64.
fn uniform(rng: &mut Rng, scale: f64) -> f64 {
    (2.0 * rng.uniform_f64() - 1.0) * scale
}

/// Several environments of one task sharing one model, stepped in parallel (rayon), for
/// evaluation and data collection.
pub struct VecEnv {
    task: Task,
    envs: Vec<MujocoEnv>,
}

/// Returns of finished evaluation episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalReport {
    /// Undiscounted return per episode, in episode order.
    pub returns: Vec<f64>,
    /// Length per episode.
    pub lengths: Vec<usize>,
}

impl EvalReport {
    /// Mean return (NaN when empty).
    pub fn mean(&self) -> f64 {
        maple_core::stats::mean(&self.returns)
    }

    /// Population standard deviation of the returns.
    pub fn std(&self) -> f64 {
        maple_core::stats::mean_std(&self.returns).1
    }
}

impl VecEnv {
    /// `n` environments of `cfg` sharing one loaded model.
    pub fn new(cfg: &MujocoConfig, n: usize) -> Result<Self, MujocoError> {
        let model = load_model(cfg)?;
        let envs = (0..n).map(|_| MujocoEnv::with_model(cfg.clone(), model.clone())).collect();
        Ok(VecEnv { task: cfg.task, envs })
    }

    /// The task every environment simulates.
    pub fn task(&self) -> Task {
        self.task
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The environments.
    pub fn envs_mut(&mut self) -> &mut [MujocoEnv] {
        &mut self.envs
    }

    /// Steps environment `i` with `actions[i*A..]` for every `i` in `which`, in parallel.
    /// Results are in `which` order and identical whatever the thread count.
    pub fn step_some(&mut self, which: &[usize], actions: &[f32]) -> Vec<StepResult> {
        let a = self.envs.first().map_or(0, |e| e.task().act_dim());
        let mut picked: Vec<(usize, &mut MujocoEnv)> =
            self.envs.iter_mut().enumerate().filter(|(i, _)| which.contains(i)).collect();
        picked.sort_by_key(|(i, _)| which.iter().position(|w| w == i));
        picked
            .into_par_iter()
            .enumerate()
            .map(|(k, (_, env))| env.step_raw(&actions[k * a..(k + 1) * a]))
            .collect()
    }

    /// Runs `episodes` episodes (spread over the environments, `len()` at a time) with a batched
    /// policy `act(obs[n, S], n) -> actions[n, A]`, resetting each environment from its own
    /// stream `rng.fork(episode index)`, so the result does not depend on the thread count or on
    /// the number of environments.
    pub fn evaluate(
        &mut self,
        episodes: usize,
        rng: &Rng,
        mut act: impl FnMut(&[f32], usize) -> Vec<f32>,
    ) -> EvalReport {
        let mut returns = vec![0.0; episodes];
        let mut lengths = vec![0usize; episodes];
        let mut next = 0usize;
        while next < episodes {
            let k = self.envs.len().min(episodes - next);
            let ids: Vec<usize> = (next..next + k).collect();
            let mut obs: Vec<Vec<f32>> = self.envs[..k]
                .par_iter_mut()
                .zip(ids.par_iter())
                .map(|(env, &ep)| env.reset(&mut rng.fork(ep as u64)))
                .collect();
            let mut live: Vec<usize> = (0..k).collect();
            while !live.is_empty() {
                let flat: Vec<f32> = live.iter().flat_map(|&i| obs[i].iter().copied()).collect();
                let actions = act(&flat, live.len());
                let results = self.step_some(&live, &actions);
                let mut still = Vec::with_capacity(live.len());
                for (&i, r) in live.iter().zip(results) {
                    returns[next + i] += r.reward;
                    lengths[next + i] += 1;
                    if !r.done() {
                        still.push(i);
                    }
                    obs[i] = r.obs;
                }
                live = still;
            }
            next += k;
        }
        EvalReport { returns, lengths }
    }
}
