//! NumPy `.npz` archives (`np.savez` / `np.savez_compressed`).

use std::io::Read;
use std::path::Path;

use ndarray::ArrayD;
use ndarray_npy::{ReadNpyError, ReadNpyExt, ReadableElement};
use serde::{Deserialize, Serialize};

use crate::d4rl::{FlatRead, ReadOptions, counted_timeouts, matrix_shape, vector_rows};
use crate::dataset::{ArrayInfo, Columns, Dataset, Format, NextObsOrigin, TimeoutOrigin};
use crate::error::{DataError, Result};
use crate::h5::guard;

/// Which archive member holds each column. The default is the D4RL names; a dataset saved
/// with other names (for example NeoRL's `obs`, `action`, `reward`, `done`, `next_obs`) is
/// read by naming them:
///
/// ```
/// let keys = maple_data::NpzKeys {
///     observations: "obs".into(),
///     actions: "action".into(),
///     rewards: "reward".into(),
///     terminals: "done".into(),
///     timeouts: None,
///     next_observations: Some("next_obs".into()),
/// };
/// # let _ = keys;
/// ```
///
/// Members are named without the `.npy` suffix. `timeouts` and `next_observations` are
/// optional: `None`, or a name that the archive does not have, means "absent" (timeouts are
/// then counted as for D4RL v0 files).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NpzKeys {
    /// `[N, S]` float.
    pub observations: String,
    /// `[N, A]` float.
    pub actions: String,
    /// `[N]` or `[N, 1]` float.
    pub rewards: String,
    /// `[N]` or `[N, 1]` bool, int or float flags.
    pub terminals: String,
    /// `[N]` or `[N, 1]` flags, optional.
    pub timeouts: Option<String>,
    /// `[N, S]` float, optional.
    pub next_observations: Option<String>,
}

impl Default for NpzKeys {
    fn default() -> Self {
        NpzKeys {
            observations: "observations".into(),
            actions: "actions".into(),
            rewards: "rewards".into(),
            terminals: "terminals".into(),
            timeouts: Some("timeouts".into()),
            next_observations: Some("next_observations".into()),
        }
    }
}

/// Deflate cannot expand more than ~1032x: a member claiming more is corrupt (zip bomb guard).
const MAX_EXPANSION: u64 = 1100;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    F32,
    F64,
    Bool,
    Int { size: usize, signed: bool },
}

impl Kind {
    fn name(self) -> String {
        match self {
            Kind::F32 => "float32".into(),
            Kind::F64 => "float64".into(),
            Kind::Bool => "bool".into(),
            Kind::Int { size, signed } => {
                format!("{}int{}", if signed { "" } else { "u" }, size * 8)
            }
        }
    }
    fn size(self) -> usize {
        match self {
            Kind::F32 => 4,
            Kind::F64 => 8,
            Kind::Bool => 1,
            Kind::Int { size, .. } => size,
        }
    }
}

/// A parsed `.npy` header.
struct Header {
    kind: std::result::Result<Kind, String>,
    shape: Vec<usize>,
    data_offset: usize,
}

/// Parses the `.npy` header (magic, version, the Python dict literal) without allocating
/// anything sized by it.
fn parse_header(bytes: &[u8]) -> std::result::Result<Header, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not a .npy member (no \\x93NUMPY magic)".into());
    }
    let (len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => {
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let end = start.checked_add(len).filter(|&e| e <= bytes.len()).ok_or("truncated header")?;
    let dict = std::str::from_utf8(&bytes[start..end]).map_err(|_| "header is not text")?;
    let field = |name: &str| -> std::result::Result<&str, String> {
        let at = dict.find(&format!("'{name}'")).ok_or(format!("header has no '{name}'"))?;
        let rest = &dict[at + name.len() + 2..];
        let colon = rest.find(':').ok_or("malformed header")?;
        Ok(rest[colon + 1..].trim_start())
    };
    let descr = field("descr")?;
    let descr = descr.strip_prefix('\'').and_then(|d| d.split('\'').next()).ok_or("bad descr")?;
    let kind = match descr {
        "<f4" | "=f4" => Ok(Kind::F32),
        "<f8" | "=f8" => Ok(Kind::F64),
        "|b1" => Ok(Kind::Bool),
        "|i1" => Ok(Kind::Int { size: 1, signed: true }),
        "|u1" => Ok(Kind::Int { size: 1, signed: false }),
        d if d.len() == 3 && (d.starts_with("<i") || d.starts_with("<u")) => {
            match d[2..].parse::<usize>() {
                Ok(size @ (2 | 4 | 8)) => Ok(Kind::Int { size, signed: d.starts_with("<i") }),
                _ => Err(d.to_string()),
            }
        }
        other => Err(other.to_string()),
    };
    let shape_text = field("shape")?;
    let close = shape_text.find(')').ok_or("bad shape")?;
    let inner = shape_text.strip_prefix('(').ok_or("bad shape")?;
    let mut shape = Vec::new();
    for part in inner[..close - 1].split(',') {
        let part = part.trim();
        if !part.is_empty() {
            shape.push(part.parse::<usize>().map_err(|_| format!("bad shape entry {part:?}"))?);
        }
    }
    Ok(Header { kind, shape, data_offset: end })
}

fn corrupt(path: &Path, key: &str, detail: impl std::fmt::Display) -> DataError {
    DataError::Corrupt {
        path: path.to_path_buf(),
        format: "NPZ",
        key: key.to_string(),
        detail: detail.to_string(),
    }
}

/// Decoded values of one member, with dtype and shape.
enum Values {
    F32(Vec<f32>),
    Bool(Vec<bool>),
}

struct Npz {
    path: std::path::PathBuf,
    archive: zip::ZipArchive<std::fs::File>,
    file_len: u64,
    names: Vec<String>,
}

impl Npz {
    fn open(path: &Path) -> Result<Npz> {
        let mut file = std::fs::File::open(path)
            .map_err(|source| DataError::Open { path: path.to_path_buf(), source })?;
        let file_len = file
            .metadata()
            .map_err(|source| DataError::Open { path: path.to_path_buf(), source })?
            .len();
        let mut magic = [0u8; 4];
        if file.read_exact(&mut magic).is_err() || &magic[..2] != b"PK" {
            return Err(DataError::UnknownFormat {
                path: path.to_path_buf(),
                detail: format!(
                    "no zip signature ({file_len} bytes long); expected an .npz archive"
                ),
            });
        }
        guard(path, "NPZ", "", || {
            let archive = zip::ZipArchive::new(file).map_err(|e| corrupt(path, "", e))?;
            let names = archive
                .file_names()
                .map(|n| n.strip_suffix(".npy").unwrap_or(n).to_string())
                .collect();
            Ok(Npz { path: path.to_path_buf(), archive, file_len, names })
        })
    }

    fn has(&self, key: &str) -> bool {
        self.names.iter().any(|n| n == key)
    }

    fn bytes(&mut self, key: &str, hint: &str) -> Result<Vec<u8>> {
        if !self.has(key) {
            return Err(DataError::MissingKey {
                path: self.path.clone(),
                key: key.to_string(),
                hint: format!("{hint}; the archive holds {:?}", self.names),
            });
        }
        let limit = self.file_len.saturating_mul(MAX_EXPANSION).saturating_add(1 << 20);
        let path = self.path.clone();
        let archive = &mut self.archive;
        guard(&path, "NPZ", key, || {
            let name = if archive.index_for_name(key).is_some() {
                key.to_string()
            } else {
                format!("{key}.npy")
            };
            let member = archive.by_name(&name).map_err(|e| corrupt(&path, key, e))?;
            let mut out = Vec::new();
            member.take(limit).read_to_end(&mut out).map_err(|e| corrupt(&path, key, e))?;
            Ok(out)
        })
    }

    /// Reads a member as f32 (float32/float64) or bool (bool/int/float flags when `flags`).
    fn read(&mut self, key: &str, hint: &str, flags: bool) -> Result<(Values, ArrayInfo)> {
        let bytes = self.bytes(key, hint)?;
        let path = self.path.clone();
        let header = parse_header(&bytes).map_err(|e| corrupt(&path, key, e))?;
        let kind = header.kind.map_err(|found| DataError::Dtype {
            path: path.clone(),
            key: key.to_string(),
            expected: "little-endian float32/float64, bool or integer".into(),
            found,
        })?;
        let have = bytes.len() - header.data_offset;
        check_payload(&path, key, &header.shape, kind, have)?;
        let info = ArrayInfo { key: key.to_string(), dtype: kind.name(), shape: header.shape };
        let values = guard(&path, "NPZ", key, || decode(&path, key, kind, flags, &bytes))?;
        Ok((values, info))
    }

    fn floats(&mut self, key: &str, hint: &str) -> Result<(Vec<f32>, ArrayInfo)> {
        match self.read(key, hint, false)? {
            (Values::F32(v), info) => Ok((v, info)),
            (Values::Bool(_), info) => Err(DataError::Dtype {
                path: self.path.clone(),
                key: key.to_string(),
                expected: "float32 or float64".into(),
                found: info.dtype,
            }),
        }
    }

    fn flags(&mut self, key: &str, hint: &str) -> Result<(Vec<bool>, ArrayInfo)> {
        match self.read(key, hint, true)? {
            (Values::Bool(v), info) => Ok((v, info)),
            (Values::F32(_), info) => Err(DataError::Dtype {
                path: self.path.clone(),
                key: key.to_string(),
                expected: "flags".into(),
                found: info.dtype,
            }),
        }
    }

    /// Reads the required per-step columns named by `keys`, checking their shapes against
    /// N = rows of observations; returns N and the columns.
    fn step_columns(
        &mut self,
        keys: &NpzKeys,
        arrays: &mut Vec<ArrayInfo>,
    ) -> Result<(usize, Columns)> {
        let p = self.path.clone();
        let (observations, info) = self.floats(&keys.observations, "observations [N, S]")?;
        let (n, obs_dim) = matrix_shape(&p, &keys.observations, &info.shape, None, None)?;
        arrays.push(info);
        if n == 0 {
            return Err(DataError::Empty {
                path: p,
                detail: format!("`{}` has 0 rows", keys.observations),
            });
        }
        let (actions, info) = self.floats(&keys.actions, "actions [N, A]")?;
        let (_, act_dim) = matrix_shape(&p, &keys.actions, &info.shape, Some(n), None)?;
        arrays.push(info);
        let (rewards, info) = self.floats(&keys.rewards, "rewards [N]")?;
        vector_rows(&p, &keys.rewards, &info.shape, Some(n))?;
        arrays.push(info);
        let terminals = self.vector_flags(&keys.terminals, "terminals [N]", n, arrays)?;
        let cols = Columns::of_steps((obs_dim, act_dim), observations, actions, rewards, terminals);
        Ok((n, cols))
    }

    /// A `[N]` or `[N, 1]` flags member, listed in `arrays`.
    fn vector_flags(
        &mut self,
        key: &str,
        hint: &str,
        n: usize,
        arrays: &mut Vec<ArrayInfo>,
    ) -> Result<Vec<bool>> {
        let (v, info) = self.flags(key, hint)?;
        vector_rows(&self.path, key, &info.shape, Some(n))?;
        arrays.push(info);
        Ok(v)
    }
}

/// Refuses a member whose shape needs more data bytes than it stores.
fn check_payload(path: &Path, key: &str, shape: &[usize], kind: Kind, have: usize) -> Result<()> {
    let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    let need = count.and_then(|c| c.checked_mul(kind.size()));
    if need.is_none_or(|need| need > have) {
        return Err(corrupt(
            path,
            key,
            format!("shape {:?} of {} needs more bytes than the {have} stored", shape, kind.name()),
        ));
    }
    Ok(())
}

/// Decodes a member's `.npy` bytes: floats as f32 (float64 narrowed), or, when `flags`,
/// bool/int/float values as "non-zero" flags.
fn decode(path: &Path, key: &str, kind: Kind, flags: bool, bytes: &[u8]) -> Result<Values> {
    let e = |e: ndarray_npy::ReadNpyError| corrupt(path, key, e);
    Ok(match (kind, flags) {
        (Kind::F32, false) => Values::F32(array::<f32>(bytes).map_err(e)?),
        (Kind::F64, false) => {
            Values::F32(array::<f64>(bytes).map_err(e)?.into_iter().map(|x| x as f32).collect())
        }
        (Kind::Bool, true) => Values::Bool(array::<bool>(bytes).map_err(e)?),
        (Kind::F32, true) => Values::Bool(nonzero::<f32>(bytes).map_err(e)?),
        (Kind::F64, true) => Values::Bool(nonzero::<f64>(bytes).map_err(e)?),
        (Kind::Int { size: 1, signed: false }, true) => {
            Values::Bool(nonzero::<u8>(bytes).map_err(e)?)
        }
        (Kind::Int { size: 1, signed: true }, true) => {
            Values::Bool(nonzero::<i8>(bytes).map_err(e)?)
        }
        (Kind::Int { size: 4, signed: true }, true) => {
            Values::Bool(nonzero::<i32>(bytes).map_err(e)?)
        }
        (Kind::Int { size: 8, signed: true }, true) => {
            Values::Bool(nonzero::<i64>(bytes).map_err(e)?)
        }
        (k, _) => {
            return Err(DataError::Dtype {
                path: path.to_path_buf(),
                key: key.to_string(),
                expected: if flags {
                    "bool, int8/uint8/int32/int64 or float flags".into()
                } else {
                    "float32 or float64".into()
                },
                found: k.name(),
            });
        }
    })
}

/// The row-major values of a `.npy` member of element type `T`.
fn array<T: ReadableElement + Clone>(bytes: &[u8]) -> std::result::Result<Vec<T>, ReadNpyError> {
    Ok(flat(ArrayD::<T>::read_npy(bytes)?))
}

/// "Non-zero" flags of a `.npy` member of numeric type `T`.
fn nonzero<T: ReadableElement + Clone + Default + PartialEq>(
    bytes: &[u8],
) -> std::result::Result<Vec<bool>, ReadNpyError> {
    Ok(array::<T>(bytes)?.into_iter().map(|x| x != T::default()).collect())
}

/// Row-major values of any array (Fortran-ordered arrays are reordered).
fn flat<T: Clone>(a: ArrayD<T>) -> Vec<T> {
    if a.is_standard_layout() { a.into_raw_vec_and_offset().0 } else { a.iter().cloned().collect() }
}

/// Reads an `.npz` archive whose members follow `keys` (D4RL names by default). The same
/// shapes, dtypes and rules as [`crate::read_d4rl`] apply.
pub fn read_npz(path: impl AsRef<Path>, keys: &NpzKeys, opts: &ReadOptions) -> Result<Dataset> {
    let path = path.as_ref();
    let mut npz = Npz::open(path)?;
    let mut arrays = Vec::new();
    let (n, mut cols) = npz.step_columns(keys, &mut arrays)?;
    let (timeouts, timeout_origin) = match &keys.timeouts {
        Some(k) if npz.has(k) => {
            (npz.vector_flags(k, "timeouts [N]", n, &mut arrays)?, TimeoutOrigin::File)
        }
        _ => counted_timeouts(&cols.terminals, opts),
    };
    cols.timeouts = timeouts;
    let (next_observations, next_origin) = match &keys.next_observations {
        Some(k) if npz.has(k) => {
            let (v, info) = npz.floats(k, "next_observations [N, S]")?;
            matrix_shape(&npz.path, k, &info.shape, Some(n), Some(cols.obs_dim))?;
            arrays.push(info);
            (Some(v), NextObsOrigin::File)
        }
        _ => (None, NextObsOrigin::Absent),
    };
    cols.next_observations = next_observations;
    let read = FlatRead { cols, timeouts: timeout_origin, next_observations: next_origin, arrays };
    read.into_dataset(&npz.path, Format::Npz, opts)
}

#[cfg(test)]
mod tests;
