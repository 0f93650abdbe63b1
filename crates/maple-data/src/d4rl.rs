//! D4RL-layout HDF5 files: the reader and the writer.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rust_hdf5::{H5File, H5Group, HBool};

use crate::dataset::{
    ArrayInfo, Column, Columns, Dataset, Format, InfoArray, MetaEntry, MetaValue, NextObsOrigin,
    Provenance, TimeoutOrigin, check_finite, count_timeouts, version_from_name,
};
use crate::error::{DataError, Result};
use crate::h5::{H5, guard};

/// Options shared by every reader.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadOptions {
    /// Episode limit used to synthesise `timeouts` for files without them (D4RL v0), exactly
    /// as `d4rl.qlearning_dataset` counts. 1000 for the Gym-MuJoCo locomotion tasks.
    pub max_episode_steps: usize,
    /// Accept NaN/inf in observations, actions, rewards and next observations instead of
    /// failing with [`DataError::NonFinite`]. `maple inspect` sets it to count them.
    pub allow_non_finite: bool,
    /// Read `infos/*` arrays.
    pub read_infos: bool,
    /// Read `metadata/*` entries.
    pub read_metadata: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            max_episode_steps: 1000,
            allow_non_finite: false,
            read_infos: true,
            read_metadata: true,
        }
    }
}

/// Checks that `shape` is `[n]` or `[n, 1]` (when `n` is known), returning the row count.
pub(crate) fn vector_rows(
    path: &Path,
    key: &str,
    shape: &[usize],
    n: Option<usize>,
) -> Result<usize> {
    let rows = match shape {
        [r] | [r, 1] => *r,
        _ => {
            return Err(DataError::Shape {
                path: path.to_path_buf(),
                key: key.to_string(),
                expected: match n {
                    Some(n) => format!("[{n}] or [{n}, 1]"),
                    None => "[N] or [N, 1]".into(),
                },
                found: shape.to_vec(),
            });
        }
    };
    if let Some(n) = n
        && rows != n
    {
        return Err(DataError::Shape {
            path: path.to_path_buf(),
            key: key.to_string(),
            expected: format!("[{n}] (N = rows of observations)"),
            found: shape.to_vec(),
        });
    }
    Ok(rows)
}

/// Checks that `shape` is `[n, width]` (`[n]` counts as width 1), returning `(rows, width)`.
pub(crate) fn matrix_shape(
    path: &Path,
    key: &str,
    shape: &[usize],
    n: Option<usize>,
    width: Option<usize>,
) -> Result<(usize, usize)> {
    let (rows, w) = match shape {
        [r] => (*r, 1),
        [r, w] => (*r, *w),
        _ => (usize::MAX, usize::MAX),
    };
    let ok = rows != usize::MAX && n.is_none_or(|n| n == rows) && width.is_none_or(|x| x == w);
    if !ok || w == 0 {
        let expected = match (n, width) {
            (Some(n), Some(w)) => format!("[{n}, {w}] (matching observations)"),
            (Some(n), None) => format!("[{n}, D] (N = rows of observations)"),
            (None, _) => "[N, D] with D > 0".into(),
        };
        return Err(DataError::Shape {
            path: path.to_path_buf(),
            key: key.to_string(),
            expected,
            found: shape.to_vec(),
        });
    }
    Ok((rows, w))
}

/// What a flat (D4RL-layout) reader has read: the columns, where `timeouts` and next
/// observations came from, and the arrays as stored.
pub(crate) struct FlatRead {
    /// Every column the file gave.
    pub(crate) cols: Columns,
    /// Where `timeouts` came from.
    pub(crate) timeouts: TimeoutOrigin,
    /// Where next observations came from.
    pub(crate) next_observations: NextObsOrigin,
    /// The arrays as stored, in reading order.
    pub(crate) arrays: Vec<ArrayInfo>,
}

impl FlatRead {
    /// Checks that the values are finite (unless `opts` allows otherwise), names the dataset
    /// after the file's stem (`hopper-medium-v2.hdf5` → `hopper-medium-v2`) and builds it.
    pub(crate) fn into_dataset(
        self,
        path: &Path,
        format: Format,
        opts: &ReadOptions,
    ) -> Result<Dataset> {
        if !opts.allow_non_finite {
            check_finite(&self.cols, path)?;
        }
        let stem = path.file_name().map(|s| {
            let s = s.to_string_lossy();
            s.split('.').next().unwrap_or(&s).to_string()
        });
        let provenance = Provenance {
            path: path.to_path_buf(),
            format,
            version: stem.as_deref().and_then(version_from_name),
            name: stem,
            timeouts: self.timeouts,
            next_observations: self.next_observations,
            arrays: self.arrays,
        };
        Dataset::from_columns(self.cols, provenance)
    }
}

/// `timeouts` for a file without them, counted as D4RL does for v0 files.
pub(crate) fn counted_timeouts(
    terminals: &[bool],
    opts: &ReadOptions,
) -> (Vec<bool>, TimeoutOrigin) {
    (
        count_timeouts(terminals, opts.max_episode_steps),
        TimeoutOrigin::Counted { max_episode_steps: opts.max_episode_steps },
    )
}

/// Reads a D4RL-layout HDF5 file.
///
/// Required: `observations` `[N, S]`, `actions` `[N, A]`, `rewards` `[N]` or `[N, 1]`,
/// `terminals` `[N]` or `[N, 1]`. Optional: `timeouts` (synthesised by D4RL's step counting
/// when absent, see [`crate::count_timeouts`]), `next_observations` `[N, S]`, `infos/*`
/// (first dimension N), `metadata/*`. float64 arrays are narrowed to f32; flags may be bool,
/// integer or float.
pub fn read_d4rl(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<Dataset> {
    let path = path.as_ref();
    let h5 = H5::open(path)?;
    refuse_minari_main_data(&h5)?;
    let mut arrays = Vec::new();
    let (n, mut cols) = read_step_columns(&h5, &mut arrays)?;
    let (timeouts, timeout_origin) = read_timeouts(&h5, n, &cols.terminals, opts, &mut arrays)?;
    cols.timeouts = timeouts;
    let (next_observations, next_origin) =
        read_next_observations(&h5, n, cols.obs_dim, &mut arrays)?;
    cols.next_observations = next_observations;
    (cols.infos, cols.metadata) = read_infos_and_metadata(&h5, n, opts, &mut arrays)?;
    let read = FlatRead { cols, timeouts: timeout_origin, next_observations: next_origin, arrays };
    read.into_dataset(&h5.path, Format::D4rlHdf5, opts)
}

/// Refuses a Minari `main_data.hdf5` (episode groups, no `observations`), naming the reader
/// that takes it.
fn refuse_minari_main_data(h5: &H5) -> Result<()> {
    if !h5.has("observations")
        && h5.group_names("").is_ok_and(|g| g.iter().any(|n| n.starts_with("episode_")))
    {
        return Err(DataError::MissingKey {
            path: h5.path.clone(),
            key: "observations".into(),
            hint: "this file holds episode_* groups: it is a Minari main_data.hdf5, read it \
                   with read_minari (or read_dataset on its folder)"
                .into(),
        });
    }
    Ok(())
}

/// Reads the required per-step columns (`observations`, `actions`, `rewards`, `terminals`),
/// checking their shapes against N = rows of observations; returns N and the columns.
fn read_step_columns(h5: &H5, arrays: &mut Vec<ArrayInfo>) -> Result<(usize, Columns)> {
    let p = &h5.path;
    let (observations, shape, _) =
        h5.read_f32("observations", "every D4RL file has `observations` [N, S]")?;
    let (n, obs_dim) = matrix_shape(p, "observations", &shape, None, None)?;
    arrays.push(h5.array_info("observations")?);
    if n == 0 {
        return Err(DataError::Empty {
            path: p.clone(),
            detail: "`observations` has 0 rows".into(),
        });
    }
    let (actions, shape, _) = h5.read_f32("actions", "every D4RL file has `actions` [N, A]")?;
    let (_, act_dim) = matrix_shape(p, "actions", &shape, Some(n), None)?;
    arrays.push(h5.array_info("actions")?);
    let (rewards, shape, _) = h5.read_f32("rewards", "every D4RL file has `rewards` [N]")?;
    vector_rows(p, "rewards", &shape, Some(n))?;
    arrays.push(h5.array_info("rewards")?);
    let (terminals, shape, _) = h5.read_bool("terminals", "every D4RL file has `terminals` [N]")?;
    vector_rows(p, "terminals", &shape, Some(n))?;
    arrays.push(h5.array_info("terminals")?);
    let cols = Columns::of_steps((obs_dim, act_dim), observations, actions, rewards, terminals);
    Ok((n, cols))
}

/// The file's `timeouts`, or D4RL's counted ones when it has none.
fn read_timeouts(
    h5: &H5,
    n: usize,
    terminals: &[bool],
    opts: &ReadOptions,
    arrays: &mut Vec<ArrayInfo>,
) -> Result<(Vec<bool>, TimeoutOrigin)> {
    if !h5.has("timeouts") {
        return Ok(counted_timeouts(terminals, opts));
    }
    let (t, shape, _) = h5.read_bool("timeouts", "")?;
    vector_rows(&h5.path, "timeouts", &shape, Some(n))?;
    arrays.push(h5.array_info("timeouts")?);
    Ok((t, TimeoutOrigin::File))
}

/// The file's `next_observations` `[N, S]`, when it has them.
fn read_next_observations(
    h5: &H5,
    n: usize,
    obs_dim: usize,
    arrays: &mut Vec<ArrayInfo>,
) -> Result<(Option<Vec<f32>>, NextObsOrigin)> {
    if !h5.has("next_observations") {
        return Ok((None, NextObsOrigin::Absent));
    }
    let (v, shape, _) = h5.read_f32("next_observations", "")?;
    matrix_shape(&h5.path, "next_observations", &shape, Some(n), Some(obs_dim))?;
    arrays.push(h5.array_info("next_observations")?);
    Ok((Some(v), NextObsOrigin::File))
}

/// Lists every `infos/*` and `metadata/*` array and reads those that `opts` asks for.
fn read_infos_and_metadata(
    h5: &H5,
    n: usize,
    opts: &ReadOptions,
    arrays: &mut Vec<ArrayInfo>,
) -> Result<(Vec<InfoArray>, Vec<MetaEntry>)> {
    let mut infos = Vec::new();
    let mut metadata = Vec::new();
    let names: Vec<String> =
        h5.dataset_names().iter().map(|s| s.trim_start_matches('/').to_string()).collect();
    for name in &names {
        if let Some(key) = name.strip_prefix("infos/") {
            arrays.push(h5.array_info(name)?);
            if opts.read_infos {
                infos.extend(read_info(h5, name, key, n)?);
            }
        } else if let Some(key) = name.strip_prefix("metadata/") {
            arrays.push(h5.array_info(name)?);
            if opts.read_metadata {
                metadata.push(MetaEntry { key: key.to_string(), value: h5.read_meta(name)? });
            }
        }
    }
    Ok((infos, metadata))
}

/// One `infos/<key>` array with one row per transition; `None` for a string-valued info.
fn read_info(h5: &H5, name: &str, key: &str, n: usize) -> Result<Option<InfoArray>> {
    let (data, shape) = match h5.read_column(name) {
        Ok(x) => x,
        // A string-valued info cannot be a per-row numeric column; skip it rather than
        // refuse the whole file (it is still listed in the provenance arrays).
        Err(DataError::Dtype { .. }) => return Ok(None),
        Err(e) => return Err(e),
    };
    if shape.first() != Some(&n) {
        return Err(DataError::Shape {
            path: h5.path.clone(),
            key: name.to_string(),
            expected: format!("[{n}, ...] (one row per transition)"),
            found: shape,
        });
    }
    Ok(Some(InfoArray { key: key.to_string(), shape, data }))
}

/// Options for [`write_d4rl`].
#[derive(Clone, Debug, PartialEq, Default)]
pub struct WriteOptions {
    /// gzip level 1-9 for chunked, compressed arrays; `None` (the default) writes contiguous,
    /// uncompressed arrays, which read fastest.
    pub gzip: Option<u32>,
}

fn werr(path: &Path, key: &str, e: impl std::fmt::Display) -> DataError {
    DataError::Write { path: path.to_path_buf(), key: key.to_string(), detail: e.to_string() }
}

/// Groups created so far, by path, so that nested keys (`metadata/policy/fc0/weight`) find or
/// create their parents.
struct Groups<'f> {
    file: &'f H5File,
    made: BTreeMap<String, H5Group>,
}

impl Groups<'_> {
    /// Creates the groups along `dir` (`a/b/c`) that do not exist yet.
    fn ensure(&mut self, path: &Path, dir: &str) -> Result<()> {
        let mut prefix = String::new();
        for part in dir.split('/') {
            let parent = prefix.clone();
            if !prefix.is_empty() {
                prefix.push('/');
            }
            prefix.push_str(part);
            if self.made.contains_key(&prefix) {
                continue;
            }
            let g = match self.made.get(&parent) {
                None => self.file.create_group(part),
                Some(p) => p.create_group(part),
            }
            .map_err(|e| werr(path, &prefix, e))?;
            self.made.insert(prefix.clone(), g);
        }
        Ok(())
    }

    /// The group holding `key` (`None` = root) and the leaf name.
    fn parent_of<'k>(&mut self, path: &Path, key: &'k str) -> Result<(Option<&H5Group>, &'k str)> {
        let Some((dir, leaf)) = key.rsplit_once('/') else { return Ok((None, key)) };
        self.ensure(path, dir)?;
        Ok((self.made.get(dir), leaf))
    }

    fn write<T: rust_hdf5::H5Type>(
        &mut self,
        path: &Path,
        key: &str,
        shape: &[usize],
        data: &[T],
        gzip: Option<u32>,
    ) -> Result<()> {
        let file = self.file;
        let (group, leaf) = self.parent_of(path, key)?;
        let mut b = match group {
            None => file.new_dataset::<T>(),
            Some(g) => g.new_dataset::<T>(),
        };
        if shape.is_empty() {
            b = b.scalar();
        } else {
            b = b.shape(shape);
            let total: usize = shape.iter().product();
            if let Some(level) = gzip
                && total > 0
            {
                // About 64k elements per chunk, whole rows.
                let row: usize = shape[1..].iter().product::<usize>().max(1);
                let rows = (65_536 / row).clamp(1, shape[0].max(1));
                let mut chunk = shape.to_vec();
                chunk[0] = rows;
                b = b.chunk(&chunk).shuffle_deflate(level);
            }
        }
        let ds = b.create(leaf).map_err(|e| werr(path, key, e))?;
        ds.write_raw(data).map_err(|e| werr(path, key, e))
    }

    fn write_text(&mut self, path: &Path, key: &str, text: &str) -> Result<()> {
        let file = self.file;
        let (group, leaf) = self.parent_of(path, key)?;
        let r = match group {
            None => file.write_vlen_strings_nd(leaf, &[text], &[]),
            Some(g) => g.write_vlen_strings_nd(leaf, &[text], &[]),
        };
        r.map(|_| ()).map_err(|e| werr(path, key, e))
    }

    fn write_column(
        &mut self,
        path: &Path,
        key: &str,
        shape: &[usize],
        col: &Column,
        gzip: Option<u32>,
    ) -> Result<()> {
        match col {
            Column::F32(v) => self.write(path, key, shape, v, gzip),
            Column::F64(v) => self.write(path, key, shape, v, gzip),
            Column::I32(v) => self.write(path, key, shape, v, gzip),
            Column::I64(v) => self.write(path, key, shape, v, gzip),
            Column::U64(v) => self.write(path, key, shape, v, gzip),
            Column::Bool(v) => {
                let b: Vec<HBool> = v.iter().map(|&x| HBool::from(x)).collect();
                self.write(path, key, shape, &b, gzip)
            }
        }
    }
}

/// Writes `dataset` in D4RL layout: `observations` / `actions` / `rewards` (float32),
/// `terminals` / `timeouts` (bool, the h5py enum), `next_observations` (float32, when the
/// dataset has them), `infos/*` and `metadata/*` in their own dtypes. Readable by h5py and by
/// `d4rl`-style loaders. The file appears atomically: it is written to a temporary sibling,
/// fsynced and renamed over `path`.
pub fn write_d4rl(path: impl AsRef<Path>, dataset: &Dataset, opts: &WriteOptions) -> Result<()> {
    let path = path.as_ref();
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| werr(path, "", e))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp: PathBuf = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = guard(path, "HDF5", "", || write_into(&tmp, path, dataset, opts))
        .and_then(|()| {
            std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(|e| werr(path, "", e))
        })
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| werr(path, "", e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn write_into(tmp: &Path, path: &Path, ds: &Dataset, opts: &WriteOptions) -> Result<()> {
    let file = H5File::create(tmp).map_err(|e| werr(path, "", e))?;
    let (n, s, a) = (ds.len(), ds.obs_dim(), ds.act_dim());
    let gz = opts.gzip;
    let mut g = Groups { file: &file, made: BTreeMap::new() };
    g.write(path, "observations", &[n, s], ds.observations(), gz)?;
    g.write(path, "actions", &[n, a], ds.actions(), gz)?;
    g.write(path, "rewards", &[n], ds.rewards(), gz)?;
    let flags = |v: &[bool]| v.iter().map(|&x| HBool::from(x)).collect::<Vec<_>>();
    g.write(path, "terminals", &[n], &flags(ds.terminals()), gz)?;
    g.write(path, "timeouts", &[n], &flags(ds.timeouts()), gz)?;
    if let Some(next) = ds.next_observations() {
        g.write(path, "next_observations", &[n, s], next, gz)?;
    }
    for info in ds.infos() {
        g.write_column(path, &format!("infos/{}", info.key), &info.shape, &info.data, gz)?;
    }
    for m in ds.metadata() {
        let key = format!("metadata/{}", m.key);
        match &m.value {
            MetaValue::Text(t) => g.write_text(path, &key, t)?,
            MetaValue::Numeric { shape, data } => g.write_column(path, &key, shape, data, None)?,
        }
    }
    drop(g);
    file.close().map_err(|e| werr(path, "", e))
}
