//! The in-memory dataset: flat typed columns, row views, episodes and provenance.

use std::ops::Range;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// The on-disk format a dataset was read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// A D4RL-layout HDF5 file (`observations`, `actions`, ... at the root).
    D4rlHdf5,
    /// A Minari dataset folder (`data/main_data.hdf5` + `data/metadata.json`).
    Minari,
    /// A NumPy `.npz` archive with D4RL key names (or a [`crate::NpzKeys`] mapping).
    Npz,
    /// Built in memory ([`Dataset::from_columns`]).
    InMemory,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::D4rlHdf5 => "D4RL HDF5",
            Format::Minari => "Minari",
            Format::Npz => "NPZ",
            Format::InMemory => "in memory",
        })
    }
}

/// Where the `timeouts` column came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum TimeoutOrigin {
    /// Read from the file's own `timeouts` (or Minari `truncations`) array.
    File,
    /// The file has no timeouts (D4RL v0): they were synthesised by D4RL's step counting with
    /// this episode limit (see [`count_timeouts`]).
    Counted {
        /// The episode limit used (D4RL's `max_episode_steps`, 1000 for locomotion).
        max_episode_steps: usize,
    },
    /// Given by the caller ([`Dataset::from_columns`]).
    Given,
}

/// Where the `next_observations` column came from, if there is one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NextObsOrigin {
    /// Read from the file's `next_observations` array.
    File,
    /// Minari: `observations[t + 1]` of the same episode (episodes store T + 1 observations).
    EpisodeObservations,
    /// Given by the caller.
    Given,
    /// The file has none (D4RL v0); only [`crate::NextObsView::QLearning`] can be used.
    Absent,
}

/// Name, dtype and shape of one array as stored in the file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArrayInfo {
    /// The key (HDF5 path, NPZ member name), e.g. `infos/qpos`.
    pub key: String,
    /// NumPy-style dtype name: `float32`, `float64`, `bool`, `int64`, `string`, ...
    pub dtype: String,
    /// The stored shape.
    pub shape: Vec<usize>,
}

/// Where a dataset came from and how it was interpreted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The file or folder it was read from (empty for in-memory datasets).
    pub path: PathBuf,
    /// Its format.
    pub format: Format,
    /// Dataset version: the `-vN` suffix of a D4RL/NPZ file name (`v0`, `v2`), or the Minari
    /// dataset id's version. `None` when the name does not say.
    pub version: Option<String>,
    /// A dataset name: the file stem, or Minari's `dataset_id`.
    pub name: Option<String>,
    /// Where `timeouts` came from.
    pub timeouts: TimeoutOrigin,
    /// Where `next_observations` came from.
    pub next_observations: NextObsOrigin,
    /// Every array as stored (dtype and shape before any conversion to `f32`/`bool`).
    pub arrays: Vec<ArrayInfo>,
}

impl Provenance {
    /// Provenance for data built in memory.
    pub fn in_memory(name: Option<String>) -> Self {
        Provenance {
            path: PathBuf::new(),
            format: Format::InMemory,
            version: None,
            name,
            timeouts: TimeoutOrigin::Given,
            next_observations: NextObsOrigin::Given,
            arrays: Vec::new(),
        }
    }
}

/// The values of an auxiliary array, in the stored element type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "dtype", content = "values")]
pub enum Column {
    /// float32
    F32(Vec<f32>),
    /// float64
    F64(Vec<f64>),
    /// int32
    I32(Vec<i32>),
    /// int64 (also any other signed width, widened)
    I64(Vec<i64>),
    /// uint64 (also any other unsigned width, widened)
    U64(Vec<u64>),
    /// bool
    Bool(Vec<bool>),
}

impl Column {
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            Column::F32(v) => v.len(),
            Column::F64(v) => v.len(),
            Column::I32(v) => v.len(),
            Column::I64(v) => v.len(),
            Column::U64(v) => v.len(),
            Column::Bool(v) => v.len(),
        }
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The NumPy dtype name.
    pub fn dtype(&self) -> &'static str {
        match self {
            Column::F32(_) => "float32",
            Column::F64(_) => "float64",
            Column::I32(_) => "int32",
            Column::I64(_) => "int64",
            Column::U64(_) => "uint64",
            Column::Bool(_) => "bool",
        }
    }
}

/// An auxiliary per-row array (`infos/*`), first dimension = number of rows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InfoArray {
    /// Key relative to `infos/`, e.g. `qpos`.
    pub key: String,
    /// Shape, `[N, ...]`.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Column,
}

/// A metadata value (`metadata/*`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MetaValue {
    /// A string (h5py writes these as scalar variable-length strings).
    Text(String),
    /// A numeric scalar (`shape == []`) or array.
    Numeric {
        /// The shape; empty for a scalar.
        shape: Vec<usize>,
        /// Row-major values.
        data: Column,
    },
}

/// One metadata entry: a key relative to `metadata/` (e.g. `algorithm`,
/// `policy/fc0/weight`) and its value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetaEntry {
    /// Key relative to `metadata/`.
    pub key: String,
    /// The value.
    pub value: MetaValue,
}

/// Per-episode facts that only Minari datasets carry.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MinariEpisode {
    /// The episode's `id` attribute.
    pub id: u64,
    /// Its `seed` attribute (stored as int64 or uint64 in the wild), if any.
    pub seed: Option<u64>,
    /// First row of the episode in the flat columns.
    pub start: usize,
    /// Number of steps T.
    pub len: usize,
    /// The HDF5 group it was read from.
    pub group: String,
}

/// The typed fields of a Minari `metadata.json` (the whole object is kept in `raw`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct MinariMetadata {
    /// `dataset_id`, e.g. `mujoco/hopper/medium-v0`.
    pub dataset_id: Option<String>,
    /// `total_episodes`.
    pub total_episodes: Option<u64>,
    /// `total_steps`.
    pub total_steps: Option<u64>,
    /// `minari_version`.
    pub minari_version: Option<String>,
    /// `algorithm_name`.
    pub algorithm_name: Option<String>,
    /// `ref_min_score` (for normalised scores).
    pub ref_min_score: Option<f64>,
    /// `ref_max_score`.
    pub ref_max_score: Option<f64>,
    /// The whole JSON object.
    pub raw: serde_json::Value,
}

/// Everything Minari-specific about a dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MinariInfo {
    /// Episodes in `id` order.
    pub episodes: Vec<MinariEpisode>,
    /// `metadata.json`.
    pub metadata: MinariMetadata,
}

/// The columns of a dataset, row-aligned, as given to [`Dataset::from_columns`].
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Columns {
    /// Observation width S.
    pub obs_dim: usize,
    /// Action width A.
    pub act_dim: usize,
    /// `[N, S]` row-major.
    pub observations: Vec<f32>,
    /// `[N, A]` row-major.
    pub actions: Vec<f32>,
    /// `[N]`.
    pub rewards: Vec<f32>,
    /// `[N]`: true where the environment terminated (a failure state, no bootstrapping).
    pub terminals: Vec<bool>,
    /// `[N]`: true where the episode was cut off by a time limit (bootstrap through it).
    pub timeouts: Vec<bool>,
    /// `[N, S]` row-major, if known.
    pub next_observations: Option<Vec<f32>>,
    /// `infos/*`.
    pub infos: Vec<InfoArray>,
    /// `metadata/*`.
    pub metadata: Vec<MetaEntry>,
}

impl Columns {
    /// The step columns a reader takes first (`[N, S]`, `[N, A]`, `[N]`, `[N]`); timeouts,
    /// next observations, infos and metadata empty.
    pub(crate) fn of_steps(
        (obs_dim, act_dim): (usize, usize),
        observations: Vec<f32>,
        actions: Vec<f32>,
        rewards: Vec<f32>,
        terminals: Vec<bool>,
    ) -> Self {
        Columns {
            obs_dim,
            act_dim,
            observations,
            actions,
            rewards,
            terminals,
            ..Columns::default()
        }
    }
}

/// An offline RL dataset: N row-aligned transitions in flat typed columns, plus provenance.
///
/// Rows are stored exactly as in the file (no row is dropped or reordered on read). Use
/// [`Dataset::transitions`] for a training view and [`Dataset::episodes`] for episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    cols: Columns,
    provenance: Provenance,
    minari: Option<MinariInfo>,
}

/// One row of a dataset (or of a [`crate::Transitions`] view), borrowed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// `[S]`
    pub observation: &'a [f32],
    /// `[A]`
    pub action: &'a [f32],
    /// The reward.
    pub reward: f32,
    /// `[S]`, when known.
    pub next_observation: Option<&'a [f32]>,
    /// The environment terminated here.
    pub terminal: bool,
    /// The episode was truncated here.
    pub timeout: bool,
}

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeEnd {
    /// The last row is terminal (a true end; no value beyond it). Wins over a timeout on the
    /// same row.
    Terminated,
    /// The last row is a timeout (cut off by a time limit; the state has a value).
    Truncated,
    /// The data stops without either flag (the last episode of a file that ends mid-episode).
    Unfinished,
}

/// An episode as a row range of a [`Dataset`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeSpan {
    /// Rows of the episode.
    pub rows: Range<usize>,
    /// How it ended.
    pub end: EpisodeEnd,
}

impl EpisodeSpan {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether the span has no rows (never true for spans from [`Dataset::episode_spans`]).
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

/// One episode, owned.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Observation width S.
    pub obs_dim: usize,
    /// Action width A.
    pub act_dim: usize,
    /// `[T, S]`
    pub observations: Vec<f32>,
    /// `[T, A]`
    pub actions: Vec<f32>,
    /// `[T]`
    pub rewards: Vec<f32>,
    /// `[T, S]`, when the dataset has next observations.
    pub next_observations: Option<Vec<f32>>,
    /// How it ended: terminated and truncated are kept apart.
    pub end: EpisodeEnd,
    /// First row in the dataset.
    pub start_row: usize,
}

impl Episode {
    /// Number of steps T.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether T = 0.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Undiscounted return, summed in f64.
    pub fn episode_return(&self) -> f64 {
        self.rewards.iter().map(|&r| r as f64).sum()
    }

    /// `true` if the episode ended in a terminal state.
    pub fn terminated(&self) -> bool {
        self.end == EpisodeEnd::Terminated
    }

    /// `true` if the episode was cut off by a time limit.
    pub fn truncated(&self) -> bool {
        self.end == EpisodeEnd::Truncated
    }
}

/// D4RL's timeout counting for files without a `timeouts` key (v0), reproduced exactly from
/// `d4rl.qlearning_dataset`: a step counter starts at 0; row `i` is a timeout when the counter
/// equals `max_episode_steps - 1`, which resets the counter to 0; a terminal row also resets it
/// to 0, but D4RL then increments it for that row, so the episode after a terminal times out
/// one row early (after `max_episode_steps - 1` rows). We keep that quirk so that the rows
/// dropped match D4RL's.
pub fn count_timeouts(terminals: &[bool], max_episode_steps: usize) -> Vec<bool> {
    let mut out = vec![false; terminals.len()];
    let mut step = 0usize;
    for (i, &terminal) in terminals.iter().enumerate() {
        if max_episode_steps > 0 && step == max_episode_steps - 1 {
            out[i] = true;
            step = 0;
            continue;
        }
        if terminal {
            step = 0;
        }
        step += 1;
    }
    out
}

impl Dataset {
    /// Builds a dataset from columns, checking every length and width.
    ///
    /// `provenance.path` is used in error messages (`<memory>` when empty).
    pub fn from_columns(cols: Columns, provenance: Provenance) -> Result<Self> {
        let path = if provenance.path.as_os_str().is_empty() {
            PathBuf::from("<memory>")
        } else {
            provenance.path.clone()
        };
        let n = cols.rewards.len();
        let shape_err = |key: &str, expected: String, found: Vec<usize>| DataError::Shape {
            path: path.clone(),
            key: key.to_string(),
            expected,
            found,
        };
        if n == 0 {
            return Err(DataError::Empty { path, detail: "`rewards` has 0 rows".into() });
        }
        if cols.obs_dim == 0 || cols.observations.len() != n * cols.obs_dim {
            return Err(shape_err(
                "observations",
                format!("[{n}, S] with S > 0 (N = len(rewards))"),
                vec![cols.observations.len() / cols.obs_dim.max(1), cols.obs_dim],
            ));
        }
        if cols.act_dim == 0 || cols.actions.len() != n * cols.act_dim {
            return Err(shape_err(
                "actions",
                format!("[{n}, A] with A > 0"),
                vec![cols.actions.len() / cols.act_dim.max(1), cols.act_dim],
            ));
        }
        for (key, len) in [("terminals", cols.terminals.len()), ("timeouts", cols.timeouts.len())] {
            if len != n {
                return Err(shape_err(key, format!("[{n}]"), vec![len]));
            }
        }
        if let Some(next) = &cols.next_observations
            && next.len() != n * cols.obs_dim
        {
            return Err(shape_err(
                "next_observations",
                format!("[{n}, {}]", cols.obs_dim),
                vec![next.len() / cols.obs_dim, cols.obs_dim],
            ));
        }
        for info in &cols.infos {
            let total: usize = info.shape.iter().product();
            if info.shape.first() != Some(&n) || total != info.data.len() {
                return Err(shape_err(
                    &format!("infos/{}", info.key),
                    format!("[{n}, ...] holding {} values", info.data.len()),
                    info.shape.clone(),
                ));
            }
        }
        Ok(Dataset { cols, provenance, minari: None })
    }

    pub(crate) fn with_minari(mut self, info: MinariInfo) -> Self {
        self.minari = Some(info);
        self
    }

    /// Number of rows N.
    pub fn len(&self) -> usize {
        self.cols.rewards.len()
    }

    /// Always false: empty datasets are rejected when built.
    pub fn is_empty(&self) -> bool {
        self.cols.rewards.is_empty()
    }

    /// Observation width S.
    pub fn obs_dim(&self) -> usize {
        self.cols.obs_dim
    }

    /// Action width A.
    pub fn act_dim(&self) -> usize {
        self.cols.act_dim
    }

    /// `[N, S]` row-major.
    pub fn observations(&self) -> &[f32] {
        &self.cols.observations
    }

    /// `[N, A]` row-major.
    pub fn actions(&self) -> &[f32] {
        &self.cols.actions
    }

    /// `[N]`
    pub fn rewards(&self) -> &[f32] {
        &self.cols.rewards
    }

    /// `[N]`
    pub fn terminals(&self) -> &[bool] {
        &self.cols.terminals
    }

    /// `[N]` (synthesised for v0 files, see [`Provenance::timeouts`]).
    pub fn timeouts(&self) -> &[bool] {
        &self.cols.timeouts
    }

    /// `[N, S]` row-major, if the source had next observations.
    pub fn next_observations(&self) -> Option<&[f32]> {
        self.cols.next_observations.as_deref()
    }

    /// `infos/*` arrays.
    pub fn infos(&self) -> &[InfoArray] {
        &self.cols.infos
    }

    /// `metadata/*` entries.
    pub fn metadata(&self) -> &[MetaEntry] {
        &self.cols.metadata
    }

    /// A metadata string by key (relative to `metadata/`).
    pub fn metadata_text(&self, key: &str) -> Option<&str> {
        self.cols.metadata.iter().find(|m| m.key == key).and_then(|m| match &m.value {
            MetaValue::Text(s) => Some(s.as_str()),
            MetaValue::Numeric { .. } => None,
        })
    }

    /// Adds or replaces a metadata entry (written by [`crate::write_d4rl`]).
    pub fn set_metadata(&mut self, key: &str, value: MetaValue) {
        match self.cols.metadata.iter_mut().find(|m| m.key == key) {
            Some(m) => m.value = value,
            None => self.cols.metadata.push(MetaEntry { key: key.to_string(), value }),
        }
    }

    /// Where the data came from.
    pub fn provenance(&self) -> &Provenance {
        &self.provenance
    }

    /// Minari episode ids, seeds and metadata (Minari datasets only).
    pub fn minari(&self) -> Option<&MinariInfo> {
        self.minari.as_ref()
    }

    /// The columns, by reference.
    pub fn columns(&self) -> &Columns {
        &self.cols
    }

    /// The columns, consuming the dataset.
    pub fn into_columns(self) -> Columns {
        self.cols
    }

    /// Observation of row `i` (`[S]`). Panics if `i >= len()`.
    pub fn observation(&self, i: usize) -> &[f32] {
        let s = self.cols.obs_dim;
        &self.cols.observations[i * s..(i + 1) * s]
    }

    /// Row `i` as stored. Panics if `i >= len()`.
    pub fn row(&self, i: usize) -> Transition<'_> {
        let (s, a) = (self.cols.obs_dim, self.cols.act_dim);
        Transition {
            observation: &self.cols.observations[i * s..(i + 1) * s],
            action: &self.cols.actions[i * a..(i + 1) * a],
            reward: self.cols.rewards[i],
            next_observation: self.cols.next_observations.as_ref().map(|n| &n[i * s..(i + 1) * s]),
            terminal: self.cols.terminals[i],
            timeout: self.cols.timeouts[i],
        }
    }

    /// Episode boundaries: an episode ends after every row that is terminal or a timeout
    /// (terminal wins when a row is both); rows after the last flag form an
    /// [`EpisodeEnd::Unfinished`] episode.
    pub fn episode_spans(&self) -> Vec<EpisodeSpan> {
        let mut spans = Vec::new();
        let mut start = 0;
        for i in 0..self.len() {
            let end = if self.cols.terminals[i] {
                Some(EpisodeEnd::Terminated)
            } else if self.cols.timeouts[i] {
                Some(EpisodeEnd::Truncated)
            } else {
                None
            };
            if let Some(end) = end {
                spans.push(EpisodeSpan { rows: start..i + 1, end });
                start = i + 1;
            }
        }
        if start < self.len() {
            spans.push(EpisodeSpan { rows: start..self.len(), end: EpisodeEnd::Unfinished });
        }
        spans
    }

    /// Copies one episode out.
    pub fn episode(&self, span: &EpisodeSpan) -> Episode {
        let (s, a) = (self.cols.obs_dim, self.cols.act_dim);
        let r = span.rows.clone();
        Episode {
            obs_dim: s,
            act_dim: a,
            observations: self.cols.observations[r.start * s..r.end * s].to_vec(),
            actions: self.cols.actions[r.start * a..r.end * a].to_vec(),
            rewards: self.cols.rewards[r.clone()].to_vec(),
            next_observations: self
                .cols
                .next_observations
                .as_ref()
                .map(|n| n[r.start * s..r.end * s].to_vec()),
            end: span.end,
            start_row: r.start,
        }
    }

    /// All episodes, in row order.
    pub fn episodes(&self) -> Vec<Episode> {
        self.episode_spans().iter().map(|s| self.episode(s)).collect()
    }
}

/// Finds the first non-finite value of a `[rows, width]` array: `(count, row, col, value)`.
pub(crate) fn first_non_finite(data: &[f32], width: usize) -> Option<(usize, usize, usize, f64)> {
    let mut first = None;
    let mut count = 0;
    for (k, &x) in data.iter().enumerate() {
        if !x.is_finite() {
            count += 1;
            if first.is_none() {
                first = Some((k / width.max(1), k % width.max(1), x as f64));
            }
        }
    }
    first.map(|(r, c, v)| (count, r, c, v))
}

/// Checks the float columns for NaN/inf, naming the first offender.
pub(crate) fn check_finite(cols: &Columns, path: &std::path::Path) -> Result<()> {
    let mut arrays: Vec<(&str, &[f32], usize)> = vec![
        ("observations", &cols.observations, cols.obs_dim),
        ("actions", &cols.actions, cols.act_dim),
        ("rewards", &cols.rewards, 1),
    ];
    if let Some(n) = &cols.next_observations {
        arrays.push(("next_observations", n, cols.obs_dim));
    }
    for (key, data, width) in arrays {
        if let Some((count, row, col, value)) = first_non_finite(data, width) {
            return Err(DataError::NonFinite {
                path: path.to_path_buf(),
                key: key.to_string(),
                count,
                row,
                col,
                value,
            });
        }
    }
    Ok(())
}

/// The `-vN` suffix of a dataset name (`hopper-medium-v2` → `v2`).
pub(crate) fn version_from_name(name: &str) -> Option<String> {
    let idx = name.rfind("-v")?;
    let digits: String = name[idx + 2..].chars().take_while(|c| c.is_ascii_digit()).collect();
    if digits.is_empty() { None } else { Some(format!("v{digits}")) }
}

#[cfg(test)]
mod tests;
