//! The locomotion task names and their fixed facts (dimensions, frame skip, model file), usable
//! without MuJoCo (termination functions, datasets, scores).

/// The locomotion task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Hopper: 3 actuators, 11-dim observation.
    Hopper,
    /// HalfCheetah: 6 actuators, 17-dim observation, never terminates.
    HalfCheetah,
    /// Walker2d: 6 actuators, 17-dim observation.
    Walker2d,
}

impl Task {
    /// All three tasks.
    pub const ALL: [Task; 3] = [Task::Hopper, Task::HalfCheetah, Task::Walker2d];

    /// The D4RL / command-line name (`hopper`, `halfcheetah`, `walker2d`).
    pub fn name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::HalfCheetah => "halfcheetah",
            Task::Walker2d => "walker2d",
        }
    }

    /// Parses `hopper`, `halfcheetah` / `half_cheetah` / `cheetah`, `walker2d` / `walker`
    /// (case-insensitive, an optional `-v4`/`-v5` style suffix is not accepted here).
    pub fn parse(s: &str) -> Option<Task> {
        match s.to_ascii_lowercase().as_str() {
            "hopper" => Some(Task::Hopper),
            "halfcheetah" | "half_cheetah" | "half-cheetah" | "cheetah" => Some(Task::HalfCheetah),
            "walker2d" | "walker" => Some(Task::Walker2d),
            _ => None,
        }
    }

    /// Observation dimension (11, 17, 17).
    pub fn obs_dim(self) -> usize {
        match self {
            Task::Hopper => 11,
            _ => 17,
        }
    }

    /// Action dimension (3, 6, 6).
    pub fn act_dim(self) -> usize {
        match self {
            Task::Hopper => 3,
            _ => 6,
        }
    }

    /// `nq` (= `nv`) of the model: 6, 9, 9.
    pub fn nq(self) -> usize {
        match self {
            Task::Hopper => 6,
            _ => 9,
        }
    }

    /// MuJoCo steps per environment step (4, 5, 4).
    pub fn frame_skip(self) -> usize {
        match self {
            Task::HalfCheetah => 5,
            _ => 4,
        }
    }

    /// The Gymnasium model file for this task and version.
    pub fn xml_file(self, version: Version) -> &'static str {
        match (self, version) {
            (Task::Hopper, _) => "hopper.xml",
            (Task::HalfCheetah, _) => "half_cheetah.xml",
            (Task::Walker2d, Version::V4) => "walker2d.xml",
            (Task::Walker2d, Version::V5) => "walker2d_v5.xml",
        }
    }

    /// Recognises the task in a dataset name (`hopper-medium-v2`, `walker_mixed`,
    /// `halfcheetah_medium_expert`, `mujoco/hopper/medium-v0`), case-insensitively.
    pub fn from_dataset_name(name: &str) -> Option<Task> {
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
    /// v1 and v2 (docs/REFERENCES.md).
    pub fn d4rl_ref_scores(self) -> (f64, f64) {
        match self {
            Task::Hopper => (-20.272305, 3234.3),
            Task::HalfCheetah => (-280.178953, 12135.0),
            Task::Walker2d => (1.629008, 4592.3),
        }
    }

    /// `ctrl_cost_weight` (1e-3, 0.1, 1e-3).
    pub fn ctrl_cost_weight(self) -> f64 {
        match self {
            Task::HalfCheetah => 0.1,
            _ => 1e-3,
        }
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which Gymnasium version's semantics.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Version {
    /// `-v4`: the D4RL-era semantics (healthy reward paid on every step, also the last).
    #[default]
    V4,
    /// `-v5`: healthy reward 0 on the terminating step; Walker2d's `walker2d_v5.xml`.
    V5,
}
