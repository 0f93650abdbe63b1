//! The per-task tables. MAPLE's ([`task_row`]; docs/REFERENCES.md R2.9 for the official table, R1.7 and R1.9 for the paper's): the rollout horizon `H`,
//! the penalty coefficient λ, the penalty clip, the epochs and the lower reward/Q bound scale
//! of each D4RL task, for MAPLE (20 members) and MAPLE-200 (200 members), under either preset.
//!
//! * `paper` (appendix): H = 10, λ = 0.25, clip 40, except λ = 4.0 on halfcheetah-medium-expert;
//!   MAPLE-200: H = 20, λ = 1.0 on hopper and 0.25 elsewhere, halfcheetah-medium-expert keeps
//!   H = 10 and λ = 4.0. The appendix gives no per-task epochs or bound scale: 1000 and ×1.
//! * `official` (`run_scripts/base.py::get_task_spec`): H = 10, λ = 0.25, clip 20, except
//!   halfcheetah-medium-expert λ = 5.0, 2000 epochs and the lower bound ×1.2; MAPLE-200: H = 20,
//!   hopper λ = 1.0, halfcheetah-medium-replay clip 4.0, halfcheetah-medium-expert H = 10,
//!   λ = 5.0, 2000 epochs, ×1.2.
//!
//! MOPO-loose takes the same row (MOPO "with MAPLE's constraints", appendix F.1). MOPO's own
//! table is [`mopo_row`], applied by [`mopo_config`].

use maple_env::Task;
use serde::{Deserialize, Serialize};

use crate::config::{DatasetKind, Preset, RunConfig};
use crate::error::RunError;
use crate::rollout::{ModelChoice, RewardClip};

/// Which ensemble size the table is for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scale {
    /// MAPLE: 20 members, 14 elites.
    #[default]
    Maple20,
    /// MAPLE-200: 200 members, 142 elites, longer rollouts.
    Maple200,
}

impl Scale {
    /// Ensemble members `K`.
    pub fn members(self) -> usize {
        match self {
            Scale::Maple20 => 20,
            Scale::Maple200 => 200,
        }
    }
}

/// One task's row of the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskRow {
    /// Rollout horizon `H`.
    pub horizon: usize,
    /// Penalty coefficient λ.
    pub lambda: f32,
    /// Clip of the penalty `U`.
    pub penalty_clip: f32,
    /// Training epochs.
    pub epochs: usize,
    /// Scale of the lower reward / Q-target bound (official: 1.2 on halfcheetah-medium-expert).
    pub lower_scale: f32,
}

/// The row for `task` and the dataset `kind` under `preset` and `scale`. `kind` is needed only
/// where the table depends on it (halfcheetah); `None` there is an error asking for it.
pub fn task_row(
    preset: Preset,
    scale: Scale,
    task: Task,
    kind: Option<DatasetKind>,
) -> Result<TaskRow, RunError> {
    let kind = match (task, kind) {
        (Task::HalfCheetah, None) => {
            return Err(RunError::Config {
                field: "dataset kind",
                value: "unknown".into(),
                why: "halfcheetah's settings depend on the dataset kind: name the file \
                      halfcheetah-<kind>-v2.hdf5 or pass --kind",
            });
        }
        (_, k) => k,
    };
    let hc_me = task == Task::HalfCheetah && kind == Some(DatasetKind::MediumExpert);
    let hc_mr = task == Task::HalfCheetah && kind == Some(DatasetKind::MediumReplay);
    let official = preset == Preset::Official;
    let mut row = TaskRow {
        horizon: 10,
        lambda: 0.25,
        penalty_clip: if official { 20.0 } else { 40.0 },
        epochs: 1000,
        lower_scale: 1.0,
    };
    if scale == Scale::Maple200 {
        row.horizon = 20;
        if task == Task::Hopper {
            row.lambda = 1.0;
        }
        if official && hc_mr {
            row.penalty_clip = 4.0;
        }
    }
    if hc_me {
        row.horizon = 10;
        if official {
            row.lambda = 5.0;
            row.epochs = 2000;
            row.lower_scale = 1.2;
        } else {
            row.lambda = 4.0;
        }
    }
    Ok(row)
}

impl RunConfig {
    /// This config with `row`'s horizon, λ, clip, epochs and lower bound scale.
    pub fn with_task_row(mut self, row: TaskRow) -> Self {
        if let RewardClip::Official { .. } = self.model.reward_clip {
            self.model.reward_clip = RewardClip::Official { lower_scale: row.lower_scale };
        }
        self.model.horizon = row.horizon;
        self.model.lambda = row.lambda;
        self.model.penalty_clip = row.penalty_clip;
        self.schedule.epochs = row.epochs;
        self
    }
}

/// MOPO's per-task rollout horizon `H` and penalty coefficient λ, from the official configs
/// `tianheyu927/mopo` `examples/config/d4rl/<task>_<kind>.py` (commit `3d632fc`; the table
/// is in `docs/ALGORITHM.md`).
pub fn mopo_row(task: Task, kind: DatasetKind) -> (usize, f32) {
    use DatasetKind::*;
    use Task::*;
    match (task, kind) {
        (Hopper, Random) => (5, 1.0),
        (Hopper, Medium) => (5, 5.0),
        (Hopper, MediumReplay) => (5, 1.0),
        (Hopper, MediumExpert) => (5, 1.0),
        (Walker2d, Random) => (1, 1.0),
        (Walker2d, Medium) => (5, 5.0),
        (Walker2d, MediumReplay) => (1, 1.0),
        (Walker2d, MediumExpert) => (1, 2.0),
        (HalfCheetah, Random) => (5, 0.5),
        (HalfCheetah, Medium) => (1, 1.0),
        (HalfCheetah, MediumReplay) => (5, 1.0),
        (HalfCheetah, MediumExpert) => (5, 5.0),
    }
}

/// MOPO's own settings on `base` (budget, batch, evaluation and networks are kept):
/// `H` and λ from [`mopo_row`], MOPO's penalty (`max_k ‖σ_k‖₂` over all members, reward
/// included, **no clip**: `penalty_clip = f32::MAX`), no reward clip, no state clip, MOPO's
/// termination functions, a fresh elite per sample per step, target entropy −3
/// (`examples/config/d4rl/base.py`). The ensemble (7 members, 5 elites) is the caller's.
pub fn mopo_config(base: &RunConfig, task: Task, kind: DatasetKind) -> RunConfig {
    let (horizon, lambda) = mopo_row(task, kind);
    let mut c = base.clone();
    let m = &mut c.model;
    m.horizon = horizon;
    m.lambda = lambda;
    m.penalty_clip = f32::MAX;
    m.penalty = maple_dynamics::Penalty::MaxStdNorm { members: maple_dynamics::MemberSet::All };
    m.reward_clip = RewardClip::None;
    m.state_clip = false;
    m.termination = maple_env::termination::Variant::Mopo;
    m.model_choice = ModelChoice::PerStep;
    c.sac.target_entropy = -3.0;
    c
}

/// MOPO's ensemble size (`num_networks = 7`, `num_elites = 5`).
pub const MOPO_MEMBERS: usize = 7;

#[cfg(test)]
mod tests;
