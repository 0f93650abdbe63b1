//! Minari datasets (HDF5 storage): `<dataset>/data/main_data.hdf5` + `data/metadata.json`.

use std::path::{Path, PathBuf};

use crate::d4rl::{ReadOptions, matrix_shape, vector_rows};
use crate::dataset::{
    ArrayInfo, Columns, Dataset, Format, MinariEpisode, MinariInfo, MinariMetadata, NextObsOrigin,
    Provenance, TimeoutOrigin, check_finite, version_from_name,
};
use crate::error::{DataError, Result};
use crate::h5::H5;

/// The `main_data.hdf5` and `metadata.json` of a Minari path: accepts the dataset folder
/// (holding `data/`), the `data/` folder itself, or `main_data.hdf5`.
pub(crate) fn minari_files(path: &Path) -> Option<(PathBuf, PathBuf)> {
    let candidates = if path.is_dir() {
        vec![path.join("data"), path.to_path_buf()]
    } else {
        vec![path.parent()?.to_path_buf()]
    };
    for dir in candidates {
        let h5 = dir.join("main_data.hdf5");
        if h5.is_file() {
            return Some((h5, dir.join("metadata.json")));
        }
    }
    None
}

fn read_metadata(path: &Path) -> Result<MinariMetadata> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| DataError::Open { path: path.to_path_buf(), source })?;
    let raw: serde_json::Value = serde_json::from_str(&text).map_err(|e| DataError::Corrupt {
        path: path.to_path_buf(),
        format: "JSON",
        key: String::new(),
        detail: e.to_string(),
    })?;
    let Some(obj) = raw.as_object() else {
        return Err(DataError::Invalid {
            path: path.to_path_buf(),
            key: "<root>".into(),
            detail: "expected a JSON object".into(),
        });
    };
    let text = |k: &str| obj.get(k).and_then(|v| v.as_str()).map(str::to_string);
    let uint = |k: &str| obj.get(k).and_then(|v| v.as_u64());
    let float = |k: &str| obj.get(k).and_then(|v| v.as_f64());
    if let Some(fmt) = text("data_format")
        && fmt != "hdf5"
    {
        return Err(DataError::Invalid {
            path: path.to_path_buf(),
            key: "data_format".into(),
            detail: format!("expected \"hdf5\", found {fmt:?} (Arrow storage is not supported)"),
        });
    }
    Ok(MinariMetadata {
        dataset_id: text("dataset_id"),
        total_episodes: uint("total_episodes"),
        total_steps: uint("total_steps"),
        minari_version: text("minari_version"),
        algorithm_name: text("algorithm_name"),
        ref_min_score: float("ref_min_score"),
        ref_max_score: float("ref_max_score"),
        raw,
    })
}

/// Reads a Minari dataset stored as HDF5.
///
/// Each episode group `episode_<k>` holds `observations` `[T + 1, S]` (the final observation
/// included), `actions` `[T, A]`, `rewards` `[T]`, `terminations` `[T]`, `truncations` `[T]`.
/// Episodes are ordered by their integer `id` attribute (group names list lexicographically:
/// `episode_0, episode_1, episode_10, ...`); `seed` may be int64 or uint64. Rows are
/// flattened: `next_observations[t] = observations[t + 1]`, `terminals = terminations`,
/// `timeouts = truncations`. An episode whose last step carries neither flag (the collector
/// stopped) gets `timeouts` set there, so that it still ends at its own boundary.
/// Dict/Tuple observation spaces (groups instead of arrays) are not supported.
pub fn read_minari(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<Dataset> {
    let path = path.as_ref();
    let (h5_path, meta_path) = locate_files(path)?;
    let metadata = read_metadata(&meta_path)?;
    let h5 = H5::open(&h5_path)?;
    let groups = episode_groups(&h5)?;
    let Flattened { cols, episodes, arrays } = flatten_episodes(&h5, &groups)?;
    let p = h5.path.clone();
    if cols.rewards.is_empty() {
        return Err(DataError::Empty { path: p, detail: "every episode has 0 steps".into() });
    }
    if !opts.allow_non_finite {
        check_finite(&cols, &p)?;
    }
    let name = metadata.dataset_id.clone();
    let provenance = Provenance {
        path: path.to_path_buf(),
        format: Format::Minari,
        version: name.as_deref().and_then(version_from_name),
        name,
        timeouts: TimeoutOrigin::File,
        next_observations: NextObsOrigin::EpisodeObservations,
        arrays,
    };
    Ok(Dataset::from_columns(cols, provenance)?.with_minari(MinariInfo { episodes, metadata }))
}

/// The `main_data.hdf5` and `metadata.json` of an existing Minari path, or the error naming
/// what is missing.
fn locate_files(path: &Path) -> Result<(PathBuf, PathBuf)> {
    if !path.exists() {
        return Err(DataError::Open {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
        });
    }
    let missing = |key: &str| DataError::MissingKey {
        path: path.to_path_buf(),
        key: key.into(),
        hint: "a Minari dataset folder holds data/main_data.hdf5 and data/metadata.json".into(),
    };
    let Some((h5_path, meta_path)) = minari_files(path) else {
        return Err(missing("data/main_data.hdf5"));
    };
    if !meta_path.is_file() {
        return Err(missing("data/metadata.json"));
    }
    Ok((h5_path, meta_path))
}

/// The episode groups with their `id` attributes, in id order; ids must be unique.
fn episode_groups(h5: &H5) -> Result<Vec<(u64, String)>> {
    let p = &h5.path;
    let mut groups = Vec::new();
    for g in h5.group_names("")? {
        let Some(id) = h5.group_attr_u64(&g, "id")? else {
            return Err(DataError::MissingKey {
                path: p.clone(),
                key: format!("{g}@id"),
                hint: "every Minari episode group has an integer `id` attribute".into(),
            });
        };
        groups.push((id, g));
    }
    if groups.is_empty() {
        return Err(DataError::Empty { path: p.clone(), detail: "no episode groups".into() });
    }
    groups.sort();
    for w in groups.windows(2) {
        if w[0].0 == w[1].0 {
            return Err(DataError::Invalid {
                path: p.clone(),
                key: format!("{}@id", w[1].1),
                detail: format!("episode id {} is also used by group {}", w[0].0, w[0].1),
            });
        }
    }
    Ok(groups)
}

/// The arrays of one episode group, checked: `T + 1` observations and `T` of the rest.
struct EpisodeArrays {
    /// `[T + 1, S]`.
    obs: Vec<f32>,
    /// `[T, A]`.
    act: Vec<f32>,
    /// `[T]`.
    rew: Vec<f32>,
    /// `[T]`.
    term: Vec<bool>,
    /// `[T]`, the last step set when neither flag ends the episode.
    trunc: Vec<bool>,
    /// Steps T.
    t: usize,
    /// Observation width S.
    s: usize,
    /// Action width A.
    a: usize,
}

/// Reads episode group `g`; `dims` are the (S, A) of the first episode, which every other
/// must match.
fn read_episode(h5: &H5, g: &str, dims: Option<(usize, usize)>) -> Result<EpisodeArrays> {
    let p = &h5.path;
    let key = |k: &str| format!("{g}/{k}");
    if h5.has_group(&key("observations")) {
        return Err(DataError::Dtype {
            path: p.clone(),
            key: key("observations"),
            expected: "an array (Box observation space)".into(),
            found: "a group (Dict/Tuple space, not supported)".into(),
        });
    }
    let hint = "Minari episode groups hold observations, actions, rewards, terminations, \
                truncations";
    let (obs, shape, _) = h5.read_f32(&key("observations"), hint)?;
    let (rows, s) = matrix_shape(p, &key("observations"), &shape, None, dims.map(|d| d.0))?;
    if rows == 0 {
        return Err(DataError::Shape {
            path: p.clone(),
            key: key("observations"),
            expected: "[T + 1, S] with T + 1 >= 1".into(),
            found: shape,
        });
    }
    let t = rows - 1;
    let (act, shape, _) = h5.read_f32(&key("actions"), hint)?;
    let (_, a) = matrix_shape(p, &key("actions"), &shape, Some(t), dims.map(|d| d.1))?;
    let (rew, shape, _) = h5.read_f32(&key("rewards"), hint)?;
    vector_rows(p, &key("rewards"), &shape, Some(t))?;
    let (term, shape, _) = h5.read_bool(&key("terminations"), hint)?;
    vector_rows(p, &key("terminations"), &shape, Some(t))?;
    let (mut trunc, shape, _) = h5.read_bool(&key("truncations"), hint)?;
    vector_rows(p, &key("truncations"), &shape, Some(t))?;
    if let Some(steps) = h5.group_attr_u64(g, "total_steps")?
        && steps as usize != t
    {
        return Err(DataError::Invalid {
            path: p.clone(),
            key: format!("{g}@total_steps"),
            detail: format!("says {steps} steps but `actions` has {t} rows"),
        });
    }
    if t > 0 && !term[t - 1] && !trunc[t - 1] {
        trunc[t - 1] = true;
    }
    Ok(EpisodeArrays { obs, act, rew, term, trunc, t, s, a })
}

/// The episodes flattened into rows, with their index and the arrays as stored.
struct Flattened {
    /// Rows of every episode in id order, `next_observations` from the episodes' observations.
    cols: Columns,
    /// Where each episode's rows are.
    episodes: Vec<MinariEpisode>,
    /// The first episode's arrays, listed as `episode_*/<key>` with the flattened row count.
    arrays: Vec<ArrayInfo>,
}

/// Reads every episode group in order and appends its rows.
fn flatten_episodes(h5: &H5, groups: &[(u64, String)]) -> Result<Flattened> {
    let mut cols = Columns::default();
    let mut next = Vec::new();
    let mut episodes = Vec::with_capacity(groups.len());
    let mut arrays: Vec<ArrayInfo> = Vec::new();
    let mut dims: Option<(usize, usize)> = None;
    for (id, g) in groups {
        let ep = read_episode(h5, g, dims)?;
        let (t, s) = (ep.t, ep.s);
        if dims.is_none() {
            dims = Some((s, ep.a));
            arrays = stored_arrays(h5, g)?;
        }
        let start = cols.rewards.len();
        cols.observations.extend_from_slice(&ep.obs[..t * s]);
        next.extend_from_slice(&ep.obs[s..]);
        cols.actions.extend_from_slice(&ep.act);
        cols.rewards.extend_from_slice(&ep.rew);
        cols.terminals.extend_from_slice(&ep.term);
        cols.timeouts.extend_from_slice(&ep.trunc);
        let seed = h5.group_attr_u64(g, "seed")?;
        episodes.push(MinariEpisode { id: *id, seed, start, len: t, group: g.clone() });
    }
    let (s, a) = dims.unwrap_or((0, 0));
    cols.obs_dim = s;
    cols.act_dim = a;
    cols.next_observations = Some(next);
    let total = cols.rewards.len();
    for info in &mut arrays {
        // The listing shows the flattened sizes: sum of T over episodes.
        if let Some(rows) = info.shape.first_mut() {
            *rows = total;
        }
    }
    Ok(Flattened { cols, episodes, arrays })
}

/// Group `g`'s five arrays as stored, keyed `episode_*/<key>`.
fn stored_arrays(h5: &H5, g: &str) -> Result<Vec<ArrayInfo>> {
    let mut arrays = Vec::new();
    for k in ["observations", "actions", "rewards", "terminations", "truncations"] {
        let mut info = h5.array_info(&format!("{g}/{k}"))?;
        info.key = format!("episode_*/{k}");
        arrays.push(info);
    }
    Ok(arrays)
}
