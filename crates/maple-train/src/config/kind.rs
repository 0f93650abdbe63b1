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
mod tests {
    use super::*;

    #[test]
    fn dataset_kinds_from_file_names() {
        let k = |p: &str| DatasetKind::from_file_name(Path::new(p));
        assert_eq!(k("data/hopper-medium-v2.hdf5"), Some(DatasetKind::Medium));
        assert_eq!(k("hopper-medium-replay-v2.hdf5"), Some(DatasetKind::MediumReplay));
        assert_eq!(k("walker_mixed.hdf5"), Some(DatasetKind::MediumReplay));
        assert_eq!(k("halfcheetah_medium_expert.hdf5"), Some(DatasetKind::MediumExpert));
        assert_eq!(k("/x/mujoco/hopper/random-v0"), Some(DatasetKind::Random));
        assert_eq!(k("hopper-full-replay-v2.hdf5"), None);
        assert_eq!(k("hopper-expert-v2.hdf5"), None);
        assert_eq!(k("mine.npz"), None);
    }
}
