//! MAPLE's per-task settings (`shared/spec/reference-implementations.md` §2.2 and §3.2): the
//! rollout horizon `H`, the penalty coefficient λ, the penalty clip, the epochs and the lower
//! reward/Q bound scale of each D4RL task, for MAPLE (20 members) and MAPLE-200 (200 members),
//! under either preset.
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
//! table is [`crate::mopo::mopo_row`].

use maple_env::Task;
use serde::{Deserialize, Serialize};

use crate::maple::{MapleConfig, MapleError, Preset};
use crate::mopo::DatasetKind;
use crate::rollout::RewardClip;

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
) -> Result<TaskRow, MapleError> {
    let kind = match (task, kind) {
        (Task::HalfCheetah, None) => {
            return Err(MapleError::Config {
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

impl MapleConfig {
    /// This config with `row`'s horizon, λ, clip, epochs and lower bound scale.
    pub fn with_task_row(self, row: TaskRow) -> Self {
        let reward_clip = match self.reward_clip {
            RewardClip::Official { .. } => RewardClip::Official { lower_scale: row.lower_scale },
            other => other,
        };
        MapleConfig {
            horizon: row.horizon,
            lambda: row.lambda,
            penalty_clip: row.penalty_clip,
            epochs: row.epochs,
            reward_clip,
            ..self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use DatasetKind::*;
    use Preset::*;
    use Scale::*;
    use Task::*;

    fn row(p: Preset, s: Scale, t: Task, k: DatasetKind) -> (usize, f32, f32, usize, f32) {
        let r = task_row(p, s, t, Some(k)).unwrap();
        (r.horizon, r.lambda, r.penalty_clip, r.epochs, r.lower_scale)
    }

    #[test]
    fn official_table_rows() {
        for t in [Hopper, Walker2d] {
            for k in DatasetKind::ALL {
                assert_eq!(row(Official, Maple20, t, k), (10, 0.25, 20.0, 1000, 1.0));
            }
        }
        for k in [Random, Medium, MediumReplay] {
            assert_eq!(row(Official, Maple20, HalfCheetah, k), (10, 0.25, 20.0, 1000, 1.0));
        }
        assert_eq!(row(Official, Maple20, HalfCheetah, MediumExpert), (10, 5.0, 20.0, 2000, 1.2));
        // MAPLE-200.
        for k in DatasetKind::ALL {
            assert_eq!(row(Official, Maple200, Walker2d, k), (20, 0.25, 20.0, 1000, 1.0));
            assert_eq!(row(Official, Maple200, Hopper, k), (20, 1.0, 20.0, 1000, 1.0));
        }
        assert_eq!(row(Official, Maple200, HalfCheetah, Medium), (20, 0.25, 20.0, 1000, 1.0));
        assert_eq!(row(Official, Maple200, HalfCheetah, MediumReplay), (20, 0.25, 4.0, 1000, 1.0));
        assert_eq!(row(Official, Maple200, HalfCheetah, MediumExpert), (10, 5.0, 20.0, 2000, 1.2));
    }

    #[test]
    fn paper_rows_and_unknown_kind() {
        assert_eq!(row(Paper, Maple20, Hopper, Medium), (10, 0.25, 40.0, 1000, 1.0));
        assert_eq!(row(Paper, Maple20, HalfCheetah, MediumExpert), (10, 4.0, 40.0, 1000, 1.0));
        assert_eq!(row(Paper, Maple200, Hopper, MediumExpert), (20, 1.0, 40.0, 1000, 1.0));
        assert_eq!(row(Paper, Maple200, HalfCheetah, MediumExpert), (10, 4.0, 40.0, 1000, 1.0));
        assert_eq!(row(Paper, Maple200, HalfCheetah, MediumReplay), (20, 0.25, 40.0, 1000, 1.0));
        // The kind matters only for halfcheetah.
        assert!(task_row(Paper, Maple20, Hopper, None).is_ok());
        let e = task_row(Official, Maple20, HalfCheetah, None).unwrap_err().to_string();
        assert!(e.contains("--kind"), "{e}");
    }

    #[test]
    fn with_task_row_sets_the_fields_and_the_bound_scale() {
        let r = task_row(Official, Maple20, HalfCheetah, Some(MediumExpert)).unwrap();
        let c = MapleConfig::official().with_task_row(r);
        assert_eq!((c.horizon, c.lambda, c.penalty_clip, c.epochs), (10, 5.0, 20.0, 2000));
        assert_eq!(c.reward_clip, RewardClip::Official { lower_scale: 1.2 });
        assert!(c.validate().is_ok());
        // The Q-target lower bound follows the scale: (r_min − 1.2·clip·λ)/(1 − γ).
        let bounds = crate::rollout::RolloutBounds::unbounded(17, -1.0, 3.0);
        let (lo, _) = c.agent_config(HalfCheetah, &bounds).q_target_bounds.unwrap();
        assert!((lo - (-1.0 - 1.2 * 20.0 * 5.0) / 0.01).abs() < 1.0, "{lo}");
    }
}
