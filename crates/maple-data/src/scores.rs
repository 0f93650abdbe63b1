//! D4RL normalised scores (`docs/REFERENCES.md` R4.2).

use serde::{Deserialize, Serialize};

/// A Gym-MuJoCo locomotion task with D4RL reference scores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Hopper (obs 11, act 3).
    Hopper,
    /// HalfCheetah (obs 17, act 6).
    HalfCheetah,
    /// Walker2d (obs 17, act 6).
    Walker2d,
}

impl Task {
    /// Recognises the task in a dataset name (`hopper-medium-v2`, `walker_mixed`,
    /// `halfcheetah_medium_expert`, `mujoco/hopper/medium-v0`), case-insensitively.
    pub fn from_name(name: &str) -> Option<Task> {
        let n = name.to_ascii_lowercase();
        if n.contains("halfcheetah") || n.contains("half_cheetah") || n.contains("cheetah") {
            Some(Task::HalfCheetah)
        } else if n.contains("hopper") {
            Some(Task::Hopper)
        } else if n.contains("walker") {
            Some(Task::Walker2d)
        } else {
            None
        }
    }

    /// D4RL's `(REF_MIN_SCORE, REF_MAX_SCORE)` (random and expert returns), identical for v0,
    /// v1 and v2.
    pub fn d4rl_ref_scores(self) -> (f64, f64) {
        match self {
            Task::Hopper => (-20.272305, 3234.3),
            Task::HalfCheetah => (-280.178953, 12135.0),
            Task::Walker2d => (1.629008, 4592.3),
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::HalfCheetah => "halfcheetah",
            Task::Walker2d => "walker2d",
        }
    }
}

/// `100 * (ret - min) / (max - min)`, D4RL's normalised score (×100).
pub fn normalized_score(ret: f64, ref_min: f64, ref_max: f64) -> f64 {
    100.0 * (ret - ref_min) / (ref_max - ref_min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_names_and_scores() {
        assert_eq!(Task::from_name("hopper-medium-v2"), Some(Task::Hopper));
        assert_eq!(Task::from_name("walker_mixed"), Some(Task::Walker2d));
        assert_eq!(Task::from_name("HalfCheetah_medium_expert"), Some(Task::HalfCheetah));
        assert_eq!(Task::from_name("pen-human-v1"), None);
        let (lo, hi) = Task::Hopper.d4rl_ref_scores();
        assert!((normalized_score(hi, lo, hi) - 100.0).abs() < 1e-12);
        assert!(normalized_score(lo, lo, hi).abs() < 1e-12);
    }
}
