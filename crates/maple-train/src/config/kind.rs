//! The D4RL dataset kinds that pick a row of the per-task tables.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// A D4RL dataset kind that MOPO's per-task table has a row for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    /// `*-random`.
    Random,
    /// `*-medium`.
    Medium,
    /// `*-medium-replay` (v0 file names: `*_mixed`).
    MediumReplay,
    /// `*-medium-expert`.
    MediumExpert,
}

impl DatasetKind {
    /// All kinds.
    pub const ALL: [DatasetKind; 4] = [
        DatasetKind::Random,
        DatasetKind::Medium,
        DatasetKind::MediumReplay,
        DatasetKind::MediumExpert,
    ];

    /// The D4RL spelling (`medium-replay`).
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Random => "random",
            DatasetKind::Medium => "medium",
            DatasetKind::MediumReplay => "medium-replay",
            DatasetKind::MediumExpert => "medium-expert",
        }
    }

    /// Parses a kind name (`medium-replay`, `medium_replay`, `mixed`, …).
    pub fn parse(s: &str) -> Option<DatasetKind> {
        match s.to_ascii_lowercase().replace('_', "-").as_str() {
            "random" => Some(DatasetKind::Random),
            "medium" => Some(DatasetKind::Medium),
            "medium-replay" | "mixed" => Some(DatasetKind::MediumReplay),
            "medium-expert" => Some(DatasetKind::MediumExpert),
            _ => None,
        }
    }

    /// The kind in a dataset file or folder name: `hopper-medium-v2.hdf5` → `Medium`,
    /// `walker_mixed.hdf5` → `MediumReplay`, `mujoco/hopper/medium-expert-v0` →
    /// `MediumExpert`. The task prefix and a `-vN` suffix are dropped; anything else
    /// (`full-replay`, `expert`, a custom name) is `None`.
    pub fn from_file_name(path: &Path) -> Option<DatasetKind> {
        let stem = path.file_stem()?.to_str()?.to_ascii_lowercase().replace('_', "-");
        let mut rest = stem.as_str();
        for prefix in
            ["halfcheetah-", "half-cheetah-", "cheetah-", "hopper-", "walker2d-", "walker-"]
        {
            if let Some(r) = rest.strip_prefix(prefix) {
                rest = r;
                break;
            }
        }
        if let Some((head, v)) = rest.rsplit_once("-v")
            && !v.is_empty()
            && v.bytes().all(|b| b.is_ascii_digit())
        {
            rest = head;
        }
        DatasetKind::parse(rest)
    }
}

#[cfg(test)]
mod tests;
