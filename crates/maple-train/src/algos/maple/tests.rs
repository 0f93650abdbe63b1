use super::*;
use crate::config::{DatasetKind, Preset, Scale, task_row};

/// The Q-target clip follows the task row's lower bound scale:
/// `(r_min − 1.2·clip·λ)/(1 − γ)` on halfcheetah-medium-expert under the official preset.
#[test]
fn the_q_target_bounds_follow_the_task_row() {
    let row = task_row(
        Preset::Official,
        Scale::Maple20,
        Task::HalfCheetah,
        Some(DatasetKind::MediumExpert),
    )
    .unwrap();
    let c = RunConfig::official().with_task_row(row);
    let bounds = RolloutBounds::unbounded(17, -1.0, 3.0);
    let (lo, hi) = agent_config(&c, Task::HalfCheetah, &bounds).q_target_bounds.unwrap();
    assert!((lo - (-1.0 - 1.2 * 20.0 * 5.0) / 0.01).abs() < 1.0, "{lo}");
    assert!((hi - 3.0 / 0.01).abs() < 1e-2, "{hi}");
}

/// Without a reward clip (`varibad`) the Bellman targets are unbounded; every clipped
/// reward bounds them.
#[test]
fn the_q_target_bounds_exist_only_for_a_clipped_reward() {
    let bounds = RolloutBounds::unbounded(11, -1.0, 3.0);
    let mut c = RunConfig::official();
    for clip in [RewardClip::Official { lower_scale: 1.0 }, RewardClip::Polixir] {
        c.model.reward_clip = clip;
        assert!(agent_config(&c, Task::Hopper, &bounds).q_target_bounds.is_some(), "{clip:?}");
    }
    c.model.reward_clip = RewardClip::None;
    assert_eq!(agent_config(&c, Task::Hopper, &bounds).q_target_bounds, None);
}
