//! What a MuJoCo task is built from: [`MujocoConfig`] and its [`Perturbation`]. Plain data,
//! compiled without the `mujoco` feature too, so run configurations that name a MuJoCo
//! evaluation environment read and write everywhere; only building the simulator
//! (`mujoco::MujocoEnv`, `mujoco::VecEnv`) needs libmujoco.

use std::path::PathBuf;

use crate::task::{Task, Version};

/// Scales applied to the model before simulation, for robustness evaluation. `1.0` everywhere
/// (the default) is the unperturbed task.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Perturbation {
    /// Multiplies `opt.gravity` (all three components).
    pub gravity: f64,
    /// Multiplies every geom's friction coefficients (slide, spin and roll).
    pub friction: f64,
    /// Multiplies every body's mass and rotational inertia (the same density scale, so the
    /// inertia stays consistent with the geometry).
    pub mass: f64,
}

impl Default for Perturbation {
    fn default() -> Self {
        Perturbation { gravity: 1.0, friction: 1.0, mass: 1.0 }
    }
}

impl Perturbation {
    /// Whether every scale is exactly 1.
    pub fn is_identity(&self) -> bool {
        *self == Perturbation::default()
    }
}

/// How to build a MuJoCo task (`mujoco::MujocoEnv`, feature `mujoco`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MujocoConfig {
    /// The task.
    pub task: Task,
    /// Gymnasium semantics version (default v4).
    pub version: Version,
    /// Model perturbation (default none).
    pub perturbation: Perturbation,
    /// Steps after which an episode is truncated (Gymnasium's `max_episode_steps`, 1000).
    pub max_episode_steps: usize,
    /// Folder holding the model XMLs; `None` = `mujoco::default_assets_dir()`
    /// (`$MAPLE_MUJOCO_ASSETS`, else the repository's `third_party/mujoco/assets`).
    pub assets_dir: Option<PathBuf>,
}

impl MujocoConfig {
    /// The task with Gymnasium v4 semantics, no perturbation, 1000-step episodes.
    pub fn new(task: Task) -> Self {
        MujocoConfig {
            task,
            version: Version::V4,
            perturbation: Perturbation::default(),
            max_episode_steps: 1000,
            assets_dir: None,
        }
    }
}
