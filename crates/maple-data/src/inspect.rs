//! Format detection, reading any supported format, and the `maple inspect` report.

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::d4rl::{ReadOptions, read_d4rl};
use crate::dataset::{
    ArrayInfo, Dataset, EpisodeEnd, EpisodeSpan, Format, NextObsOrigin, TimeoutOrigin,
};
use crate::error::{DataError, Result};
use crate::h5::has_hdf5_signature;
use crate::minari::{minari_files, read_minari};
use crate::npz::{NpzKeys, read_npz};
use crate::scores::{Task, normalized_score};
use crate::views::NextObsView;

/// Detects the format of `path`: a folder (or a `main_data.hdf5` beside a `metadata.json`) is
/// Minari, a file with the HDF5 signature is D4RL HDF5, a zip archive is NPZ.
pub fn detect_format(path: impl AsRef<Path>) -> Result<Format> {
    let path = path.as_ref();
    let meta = std::fs::metadata(path)
        .map_err(|source| DataError::Open { path: path.to_path_buf(), source })?;
    if meta.is_dir() {
        return match minari_files(path) {
            Some(_) => Ok(Format::Minari),
            None => Err(DataError::UnknownFormat {
                path: path.to_path_buf(),
                detail: "a folder without data/main_data.hdf5 (not a Minari dataset)".into(),
            }),
        };
    }
    let open = |source| DataError::Open { path: path.to_path_buf(), source };
    if has_hdf5_signature(path).map_err(open)? {
        let is_minari = path.file_name().is_some_and(|n| n == "main_data.hdf5")
            && path.parent().is_some_and(|d| d.join("metadata.json").is_file());
        return Ok(if is_minari { Format::Minari } else { Format::D4rlHdf5 });
    }
    let mut magic = [0u8; 4];
    let n = std::io::Read::read(&mut std::fs::File::open(path).map_err(open)?, &mut magic)
        .map_err(|source| DataError::Open { path: path.to_path_buf(), source })?;
    if n == 4 && &magic[..2] == b"PK" {
        return Ok(Format::Npz);
    }
    Err(DataError::UnknownFormat {
        path: path.to_path_buf(),
        detail: format!(
            "neither HDF5 (no signature) nor NPZ (no zip header) nor a Minari folder; \
             {} bytes, starting {:02x?}",
            meta.len(),
            &magic[..n]
        ),
    })
}

/// Reads `path` in whatever supported format it is ([`detect_format`]); NPZ archives are read
/// with the D4RL key names.
pub fn read_dataset(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<Dataset> {
    let path = path.as_ref();
    match detect_format(path)? {
        Format::D4rlHdf5 => read_d4rl(path, opts),
        Format::Minari => read_minari(path, opts),
        Format::Npz => read_npz(path, &NpzKeys::default(), opts),
        Format::InMemory => unreachable_in_memory(path),
    }
}

fn unreachable_in_memory(path: &Path) -> Result<Dataset> {
    // detect_format never returns InMemory; answer with an error rather than panic.
    Err(DataError::UnknownFormat { path: path.to_path_buf(), detail: "in-memory format".into() })
}

/// Summary statistics of a list of numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Median (mean of the two middle values for an even count).
    pub median: f64,
}

impl Stats {
    /// Statistics of the finite values of `xs`; `None` when there are none.
    pub fn of(xs: impl IntoIterator<Item = f64>) -> Option<Stats> {
        let mut v: Vec<f64> = xs.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        let mid = v.len() / 2;
        let median = if v.len() % 2 == 1 { v[mid] } else { (v[mid - 1] + v[mid]) / 2.0 };
        Some(Stats { min: v[0], max: v[v.len() - 1], mean, std: var.sqrt(), median })
    }
}

/// Episode counts and lengths.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// Number of episodes.
    pub count: usize,
    /// Ended by a terminal row.
    pub terminated: usize,
    /// Ended by a timeout row.
    pub truncated: usize,
    /// Running into the end of the data without a flag.
    pub unfinished: usize,
    /// Length distribution.
    pub length: Option<Stats>,
}

/// The behaviour data's normalised score.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScoreSummary {
    /// Where the reference scores came from (`D4RL hopper`, `Minari metadata`).
    pub source: String,
    /// Reference minimum (random policy) return.
    pub ref_min: f64,
    /// Reference maximum (expert policy) return.
    pub ref_max: f64,
    /// Which episodes the score is over.
    pub over: String,
    /// Normalised (×100) scores of those episodes' returns.
    pub score: Stats,
}

/// NaN/inf counts of one array.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NonFiniteCount {
    /// The array.
    pub key: String,
    /// NaN values.
    pub nan: usize,
    /// ±inf values.
    pub inf: usize,
}

/// Everything `maple inspect` reports about a dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InspectReport {
    /// The file or folder.
    pub path: String,
    /// Detected format.
    pub format: Format,
    /// Dataset version (`v0`, `v2`, ...), when the name says.
    pub version: Option<String>,
    /// Dataset name.
    pub name: Option<String>,
    /// The locomotion task, when the name or metadata says.
    pub task: Option<Task>,
    /// File size in bytes (summed over a Minari folder's data files).
    pub bytes: u64,
    /// Rows N.
    pub transitions: usize,
    /// Observation width S.
    pub obs_dim: usize,
    /// Action width A.
    pub act_dim: usize,
    /// Arrays as stored.
    pub arrays: Vec<ArrayInfo>,
    /// Where `timeouts` came from.
    pub timeouts_origin: TimeoutOrigin,
    /// Where next observations come from.
    pub next_observations: NextObsOrigin,
    /// Terminal rows.
    pub terminals: usize,
    /// Timeout rows.
    pub timeouts: usize,
    /// Rows flagged both terminal and timeout (they end a terminated episode).
    pub terminal_and_timeout: usize,
    /// Transitions in the `qlearning_dataset` view (timeout rows and the last row dropped).
    pub qlearning_transitions: usize,
    /// Rows inside an episode whose stored next observation differs from the following row's
    /// observation (`None` without stored next observations).
    pub next_obs_mismatches: Option<usize>,
    /// Episodes.
    pub episodes: EpisodeSummary,
    /// Undiscounted episode returns.
    pub returns: Option<Stats>,
    /// Normalised score, where reference scores are known.
    pub normalized_score: Option<ScoreSummary>,
    /// Per-step rewards.
    pub rewards: Option<Stats>,
    /// NaN/inf counts per float array (only arrays that have some).
    pub non_finite: Vec<NonFiniteCount>,
    /// Per-dimension minimum of the observations (NaN ignored).
    pub obs_min: Vec<f32>,
    /// Per-dimension maximum of the observations.
    pub obs_max: Vec<f32>,
    /// Per-dimension minimum of the actions.
    pub act_min: Vec<f32>,
    /// Per-dimension maximum of the actions.
    pub act_max: Vec<f32>,
}

fn min_max(data: &[f32], width: usize) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; width];
    let mut hi = vec![f32::NEG_INFINITY; width];
    for row in data.chunks_exact(width) {
        for (j, &x) in row.iter().enumerate() {
            // f32::min/max ignore NaN.
            lo[j] = lo[j].min(x);
            hi[j] = hi[j].max(x);
        }
    }
    (lo, hi)
}

fn non_finite(key: &str, data: &[f32]) -> Option<NonFiniteCount> {
    let nan = data.iter().filter(|x| x.is_nan()).count();
    let inf = data.iter().filter(|x| x.is_infinite()).count();
    (nan + inf > 0).then(|| NonFiniteCount { key: key.to_string(), nan, inf })
}

fn folder_bytes(path: &Path) -> u64 {
    if path.is_file() {
        return std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    }
    match minari_files(path) {
        Some((h5, meta)) => {
            [h5, meta].iter().filter_map(|p| std::fs::metadata(p).ok()).map(|m| m.len()).sum()
        }
        None => 0,
    }
}

/// Reads `path` (any format, NaN/inf allowed so they can be counted) and reports on it.
pub fn inspect(path: impl AsRef<Path>) -> Result<InspectReport> {
    let path = path.as_ref();
    let opts = ReadOptions { allow_non_finite: true, ..ReadOptions::default() };
    let ds = read_dataset(path, &opts)?;
    Ok(inspect_dataset(&ds, path))
}

/// The report for an already-read dataset.
pub fn inspect_dataset(ds: &Dataset, path: &Path) -> InspectReport {
    let prov = ds.provenance();
    let (s, a, n) = (ds.obs_dim(), ds.act_dim(), ds.len());
    let spans = ds.episode_spans();
    let returns: Vec<f64> = spans
        .iter()
        .map(|sp| ds.rewards()[sp.rows.clone()].iter().map(|&r| r as f64).sum())
        .collect();
    let task = task_of(ds, path);
    let normalized_score =
        reference_scores(ds, task).and_then(|refs| score_summary(&spans, &returns, refs));
    let (obs_min, obs_max) = min_max(ds.observations(), s);
    let (act_min, act_max) = min_max(ds.actions(), a);
    let terminals = ds.terminals().iter().filter(|&&t| t).count();
    let timeouts = ds.timeouts().iter().filter(|&&t| t).count();
    let both = ds.terminals().iter().zip(ds.timeouts()).filter(|(a, b)| **a && **b).count();
    let qlearning = ds.transitions(NextObsView::QLearning).map(|t| t.len()).unwrap_or(0);
    InspectReport {
        path: path.display().to_string(),
        format: prov.format,
        version: prov.version.clone(),
        name: prov.name.clone(),
        task,
        bytes: folder_bytes(path),
        transitions: n,
        obs_dim: s,
        act_dim: a,
        arrays: prov.arrays.clone(),
        timeouts_origin: prov.timeouts,
        next_observations: prov.next_observations,
        terminals,
        timeouts,
        terminal_and_timeout: both,
        qlearning_transitions: qlearning,
        next_obs_mismatches: next_obs_mismatches(ds, &spans),
        episodes: episode_summary(&spans),
        returns: Stats::of(returns.iter().copied()),
        normalized_score,
        rewards: Stats::of(ds.rewards().iter().map(|&r| r as f64)),
        non_finite: non_finite_counts(ds),
        obs_min,
        obs_max,
        act_min,
        act_max,
    }
}

/// The locomotion task: from the dataset's or the file's name, else from its metadata
/// (D4RL-style `metadata/env_name`, or the `metadata/env` our collector writes, "Hopper-v4").
fn task_of(ds: &Dataset, path: &Path) -> Option<Task> {
    let name_task =
        ds.provenance().name.as_deref().and_then(Task::from_dataset_name).or_else(|| {
            path.file_name().and_then(|f| Task::from_dataset_name(&f.to_string_lossy()))
        });
    let meta_task = ds
        .metadata_text("env_name")
        .and_then(Task::from_dataset_name)
        .or_else(|| ds.metadata_text("env").and_then(Task::from_dataset_name));
    name_task.or(meta_task)
}

/// Where the reference scores come from and the (min, max) returns: Minari metadata first,
/// else D4RL's for the task.
fn reference_scores(ds: &Dataset, task: Option<Task>) -> Option<(String, f64, f64)> {
    let minari_refs =
        ds.minari().and_then(|m| Some((m.metadata.ref_min_score?, m.metadata.ref_max_score?)));
    match (minari_refs, ds.provenance().format, task) {
        (Some((lo, hi)), _, _) => {
            Some(("Minari metadata ref_min_score/ref_max_score".to_string(), lo, hi))
        }
        // Minari's mujoco/* datasets are a different benchmark (Gymnasium v5): D4RL's reference
        // scores do not apply to them.
        (None, Format::Minari, _) => None,
        (None, _, Some(t)) => {
            let (lo, hi) = t.d4rl_ref_scores();
            Some((format!("D4RL {}", t.name()), lo, hi))
        }
        _ => None,
    }
}

/// The normalised score of the complete episodes' returns (of all when none is complete).
fn score_summary(
    spans: &[EpisodeSpan],
    returns: &[f64],
    (source, lo, hi): (String, f64, f64),
) -> Option<ScoreSummary> {
    let complete: Vec<f64> = spans
        .iter()
        .zip(returns)
        .filter(|(sp, _)| sp.end != EpisodeEnd::Unfinished)
        .map(|(_, &r)| r)
        .collect();
    let (over, score_returns) = if complete.is_empty() {
        ("all episodes (none is complete)".to_string(), returns.to_vec())
    } else {
        (format!("{} complete episodes", complete.len()), complete)
    };
    Stats::of(score_returns.iter().map(|&r| normalized_score(r, lo, hi)))
        .map(|score| ScoreSummary { source, ref_min: lo, ref_max: hi, over, score })
}

/// Rows inside an episode whose stored next observation differs from the following row's
/// observation; `None` without stored next observations.
fn next_obs_mismatches(ds: &Dataset, spans: &[EpisodeSpan]) -> Option<usize> {
    let s = ds.obs_dim();
    ds.next_observations().map(|next| {
        spans
            .iter()
            .flat_map(|sp| sp.rows.start..sp.rows.end.saturating_sub(1))
            .filter(|&i| next[i * s..(i + 1) * s] != ds.observations()[(i + 1) * s..(i + 2) * s])
            .count()
    })
}

/// NaN/inf counts of the float arrays that have some.
fn non_finite_counts(ds: &Dataset) -> Vec<NonFiniteCount> {
    let mut nf = Vec::new();
    nf.extend(non_finite("observations", ds.observations()));
    nf.extend(non_finite("actions", ds.actions()));
    nf.extend(non_finite("rewards", ds.rewards()));
    if let Some(next) = ds.next_observations() {
        nf.extend(non_finite("next_observations", next));
    }
    nf
}

/// Episode counts by how they end, and their length distribution.
fn episode_summary(spans: &[EpisodeSpan]) -> EpisodeSummary {
    let count = |e: EpisodeEnd| spans.iter().filter(|sp| sp.end == e).count();
    EpisodeSummary {
        count: spans.len(),
        terminated: count(EpisodeEnd::Terminated),
        truncated: count(EpisodeEnd::Truncated),
        unfinished: count(EpisodeEnd::Unfinished),
        length: Stats::of(spans.iter().map(|sp| sp.len() as f64)),
    }
}

fn fmt_stats(f: &mut fmt::Formatter<'_>, label: &str, s: &Option<Stats>) -> fmt::Result {
    match s {
        Some(s) => writeln!(
            f,
            "  {label:<18} min {:.3}  median {:.3}  mean {:.3}  max {:.3}  std {:.3}",
            s.min, s.median, s.mean, s.max, s.std
        ),
        None => writeln!(f, "  {label:<18} -"),
    }
}

fn fmt_dims(v: &[f32]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.3}")).collect();
    format!("[{}]", parts.join(", "))
}

impl fmt::Display for InspectReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.fmt_header(f)?;
        self.fmt_flags(f)?;
        self.fmt_episodes(f)?;
        self.fmt_values(f)
    }
}

impl InspectReport {
    /// The path, format, name, task, size, row counts and the arrays as stored.
    fn fmt_header(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", self.path)?;
        writeln!(
            f,
            "  format             {}{}",
            self.format,
            self.version.as_ref().map(|v| format!(" ({v})")).unwrap_or_default()
        )?;
        if let Some(name) = &self.name {
            writeln!(f, "  name               {name}")?;
        }
        if let Some(task) = self.task {
            writeln!(f, "  task               {}", task.name())?;
        }
        writeln!(f, "  size               {} bytes", self.bytes)?;
        writeln!(
            f,
            "  transitions        {} (obs dim {}, action dim {}); qlearning view keeps {}",
            self.transitions, self.obs_dim, self.act_dim, self.qlearning_transitions
        )?;
        writeln!(f, "  arrays")?;
        for a in &self.arrays {
            writeln!(f, "    {:<32} {:<8} {:?}", a.key, a.dtype, a.shape)?;
        }
        Ok(())
    }

    /// The terminal/timeout flag counts and where next observations come from.
    fn fmt_flags(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let origin = match self.timeouts_origin {
            TimeoutOrigin::File => "from the file".to_string(),
            TimeoutOrigin::Counted { max_episode_steps } => {
                format!("counted ({max_episode_steps}-step limit; the file has none)")
            }
            TimeoutOrigin::Given => "given".to_string(),
        };
        writeln!(
            f,
            "  flags              {} terminal, {} timeout ({origin}), {} both",
            self.terminals, self.timeouts, self.terminal_and_timeout
        )?;
        let next = match (self.next_observations, self.next_obs_mismatches) {
            (NextObsOrigin::Absent, _) => "absent (only the qlearning view works)".to_string(),
            (o, Some(m)) => format!("{o:?}; {m} in-episode rows disagree with the next row's obs"),
            (o, None) => format!("{o:?}"),
        };
        writeln!(f, "  next observations  {next}")
    }

    /// Episode counts, length/return/reward statistics and the normalised score.
    fn fmt_episodes(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let e = &self.episodes;
        writeln!(
            f,
            "  episodes           {} ({} terminated, {} truncated, {} unfinished)",
            e.count, e.terminated, e.truncated, e.unfinished
        )?;
        fmt_stats(f, "episode length", &e.length)?;
        fmt_stats(f, "episode return", &self.returns)?;
        fmt_stats(f, "reward", &self.rewards)?;
        match &self.normalized_score {
            Some(s) => {
                writeln!(
                    f,
                    "  normalised score   mean {:.2} (min {:.2}, max {:.2}) over {}; refs {} .. {} ({})",
                    s.score.mean, s.score.min, s.score.max, s.over, s.ref_min, s.ref_max, s.source
                )
            }
            None => writeln!(f, "  normalised score   - (task unknown)"),
        }
    }

    /// NaN/inf counts and the per-dimension observation and action ranges.
    fn fmt_values(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.non_finite.is_empty() {
            writeln!(f, "  non-finite         none")?;
        } else {
            for nf in &self.non_finite {
                writeln!(f, "  non-finite         {}: {} NaN, {} inf", nf.key, nf.nan, nf.inf)?;
            }
        }
        writeln!(f, "  obs min            {}", fmt_dims(&self.obs_min))?;
        writeln!(f, "  obs max            {}", fmt_dims(&self.obs_max))?;
        writeln!(f, "  action min         {}", fmt_dims(&self.act_min))?;
        write!(f, "  action max         {}", fmt_dims(&self.act_max))
    }
}
