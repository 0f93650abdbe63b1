//! A thin, panic-proof layer over `rust-hdf5`: typed reads with conversion to `f32`/`bool`,
//! size checks before any allocation, and every library call run under [`guard`], which turns
//! a panic inside the decoder (a malformed file can trigger one) into [`DataError::Corrupt`].

use std::cell::Cell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Once;

use rust_hdf5::{DatatypeMessage, H5File};

use crate::dataset::{ArrayInfo, Column, MetaValue};
use crate::error::{DataError, Result};

/// The HDF5 signature; it sits at offset 0, 512, 1024, 2048, ... (after a user block).
const SIGNATURE: &[u8; 8] = b"\x89HDF\r\n\x1a\n";

/// Deflate cannot expand data by more than ~1032x; anything claiming more than this many bytes
/// per file byte is corrupt, and refusing it avoids a huge allocation.
const MAX_EXPANSION: u64 = 1100;

thread_local! {
    static QUIET: Cell<bool> = const { Cell::new(false) };
}
static HOOK: Once = Once::new();

/// Runs `f`, converting a panic into [`DataError::Corrupt`]. While `f` runs on this thread the
/// panic message is not printed (the default hook still prints for every other panic).
pub(crate) fn guard<T>(
    path: &Path,
    format: &'static str,
    key: &str,
    f: impl FnOnce() -> Result<T>,
) -> Result<T> {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
    let was = QUIET.with(|q| q.replace(true));
    let out = catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(was));
    match out {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(DataError::Corrupt {
                path: path.to_path_buf(),
                format,
                key: key.to_string(),
                detail: format!("the decoder failed on malformed data ({msg})"),
            })
        }
    }
}

/// The element type of an HDF5 array, as far as this crate cares.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Dtype {
    F16,
    F32,
    F64,
    Int { size: usize, signed: bool },
    Bool,
    Text,
    Other(String),
}

impl Dtype {
    fn of(dt: &DatatypeMessage) -> Dtype {
        match dt {
            DatatypeMessage::FloatingPoint { size: 2, .. } => Dtype::F16,
            DatatypeMessage::FloatingPoint { size: 4, .. } => Dtype::F32,
            DatatypeMessage::FloatingPoint { size: 8, .. } => Dtype::F64,
            DatatypeMessage::FixedPoint { size, signed, .. } => {
                Dtype::Int { size: *size as usize, signed: *signed }
            }
            DatatypeMessage::Enum { base, members } => {
                let names: Vec<&str> = members.iter().map(|m| m.name.as_str()).collect();
                let base_is_byte = matches!(**base, DatatypeMessage::FixedPoint { size: 1, .. });
                if base_is_byte
                    && names.len() == 2
                    && names.contains(&"FALSE")
                    && names.contains(&"TRUE")
                {
                    Dtype::Bool
                } else {
                    match Dtype::of(base) {
                        d @ Dtype::Int { .. } => d,
                        _ => Dtype::Other(format!("{dt}")),
                    }
                }
            }
            DatatypeMessage::FixedString { .. } | DatatypeMessage::VarLenString { .. } => {
                Dtype::Text
            }
            other => Dtype::Other(format!("{other}")),
        }
    }

    pub(crate) fn name(&self) -> String {
        match self {
            Dtype::F16 => "float16".into(),
            Dtype::F32 => "float32".into(),
            Dtype::F64 => "float64".into(),
            Dtype::Int { size, signed: true } => format!("int{}", size * 8),
            Dtype::Int { size, signed: false } => format!("uint{}", size * 8),
            Dtype::Bool => "bool".into(),
            Dtype::Text => "string".into(),
            Dtype::Other(s) => s.clone(),
        }
    }

    fn element_size(&self) -> u64 {
        match self {
            Dtype::F16 => 2,
            Dtype::F32 => 4,
            Dtype::F64 => 8,
            Dtype::Int { size, .. } => *size as u64,
            Dtype::Bool => 1,
            Dtype::Text | Dtype::Other(_) => 1,
        }
    }
}

/// An open HDF5 file with its path (for error messages).
pub(crate) struct H5 {
    file: H5File,
    pub(crate) path: PathBuf,
    file_len: u64,
    names: Vec<String>,
}

/// Whether the first bytes of a file carry the HDF5 signature (at 0 or a user-block offset).
pub(crate) fn has_hdf5_signature(path: &Path) -> std::io::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path)?;
    let len = f.metadata()?.len();
    let mut offset = 0u64;
    while offset + 8 <= len {
        let mut buf = [0u8; 8];
        f.seek(SeekFrom::Start(offset))?;
        f.read_exact(&mut buf)?;
        if &buf == SIGNATURE {
            return Ok(true);
        }
        offset = if offset == 0 { 512 } else { offset * 2 };
        if offset > (1 << 20) {
            break;
        }
    }
    Ok(false)
}

fn corrupt(path: &Path, key: &str, e: impl std::fmt::Display) -> DataError {
    DataError::Corrupt {
        path: path.to_path_buf(),
        format: "HDF5",
        key: key.to_string(),
        detail: e.to_string(),
    }
}

impl H5 {
    /// Opens `path` for reading. A missing file is [`DataError::Open`], a file without the HDF5
    /// signature is [`DataError::UnknownFormat`], one that fails to parse is
    /// [`DataError::Corrupt`].
    pub(crate) fn open(path: &Path) -> Result<H5> {
        let meta = std::fs::metadata(path)
            .map_err(|source| DataError::Open { path: path.to_path_buf(), source })?;
        if meta.is_dir() {
            return Err(DataError::UnknownFormat {
                path: path.to_path_buf(),
                detail: "expected an HDF5 file, found a folder".into(),
            });
        }
        let sig = has_hdf5_signature(path)
            .map_err(|source| DataError::Open { path: path.to_path_buf(), source })?;
        if !sig {
            return Err(DataError::UnknownFormat {
                path: path.to_path_buf(),
                detail: format!(
                    "no HDF5 signature in the first bytes ({} bytes long); expected an HDF5 file",
                    meta.len()
                ),
            });
        }
        guard(path, "HDF5", "", || {
            // Shared advisory lock where the filesystem supports it, no failure where it
            // does not (read-only media, NFS).
            let file = H5File::options()
                .best_effort_locking()
                .open(path)
                .map_err(|e| corrupt(path, "", e))?;
            let names = file.dataset_names();
            Ok(H5 { file, path: path.to_path_buf(), file_len: meta.len(), names })
        })
    }

    /// Every dataset path in the file (`infos/qpos`, `episode_3/actions`, ...).
    pub(crate) fn dataset_names(&self) -> &[String] {
        &self.names
    }

    /// Whether a dataset exists at `key`.
    pub(crate) fn has(&self, key: &str) -> bool {
        let k = key.trim_start_matches('/');
        self.names.iter().any(|n| n.trim_start_matches('/') == k)
    }

    /// Names of the sub-groups of `group` ("" or "/" for the root).
    pub(crate) fn group_names(&self, group: &str) -> Result<Vec<String>> {
        guard(&self.path, "HDF5", group, || {
            let g = if group.is_empty() || group == "/" {
                self.file.root_group()
            } else {
                self.file.root_group().group(group).map_err(|e| corrupt(&self.path, group, e))?
            };
            g.group_names().map_err(|e| corrupt(&self.path, group, e))
        })
    }

    /// Whether a group exists at `group`.
    pub(crate) fn has_group(&self, group: &str) -> bool {
        guard(&self.path, "HDF5", group, || Ok(self.file.root_group().group(group).is_ok()))
            .unwrap_or(false)
    }

    fn missing(&self, key: &str, hint: &str) -> DataError {
        DataError::MissingKey { path: self.path.clone(), key: key.to_string(), hint: hint.into() }
    }

    /// Shape and dtype of `key`; [`DataError::MissingKey`] (with `hint`) when absent.
    pub(crate) fn info(&self, key: &str, hint: &str) -> Result<(Vec<usize>, Dtype)> {
        if !self.has(key) {
            return Err(self.missing(key, hint));
        }
        guard(&self.path, "HDF5", key, || {
            let ds = self.file.dataset(key).map_err(|e| corrupt(&self.path, key, e))?;
            let dt = ds.datatype().map_err(|e| corrupt(&self.path, key, e))?;
            Ok((ds.shape(), Dtype::of(&dt)))
        })
    }

    /// [`ArrayInfo`] of `key`.
    pub(crate) fn array_info(&self, key: &str) -> Result<ArrayInfo> {
        let (shape, dtype) = self.info(key, "")?;
        Ok(ArrayInfo { key: key.trim_start_matches('/').to_string(), dtype: dtype.name(), shape })
    }

    fn check_size(&self, key: &str, shape: &[usize], dtype: &Dtype) -> Result<()> {
        let elems = shape.iter().try_fold(1u64, |acc, &d| acc.checked_mul(d as u64));
        let bytes = elems.and_then(|e| e.checked_mul(dtype.element_size()));
        let limit = self.file_len.saturating_mul(MAX_EXPANSION).saturating_add(1 << 20);
        match bytes {
            Some(b) if b <= limit => Ok(()),
            _ => Err(corrupt(
                &self.path,
                key,
                format!(
                    "shape {shape:?} of {} claims more data than a {}-byte file can hold",
                    dtype.name(),
                    self.file_len
                ),
            )),
        }
    }

    /// Reads a float array as `f32` (float64 is narrowed, float16 widened). Returns the values,
    /// the stored shape and dtype.
    pub(crate) fn read_f32(&self, key: &str, hint: &str) -> Result<(Vec<f32>, Vec<usize>, Dtype)> {
        let (shape, dtype) = self.info(key, hint)?;
        self.check_size(key, &shape, &dtype)?;
        let values = guard(&self.path, "HDF5", key, || {
            let ds = self.file.dataset(key).map_err(|e| corrupt(&self.path, key, e))?;
            let r = match dtype {
                Dtype::F32 => ds.read_raw::<f32>(),
                Dtype::F64 => {
                    ds.read_raw::<f64>().map(|v| v.into_iter().map(|x| x as f32).collect())
                }
                Dtype::F16 => ds.read_numeric_as::<f32>(),
                _ => {
                    return Err(DataError::Dtype {
                        path: self.path.clone(),
                        key: key.to_string(),
                        expected: "float32 or float64".into(),
                        found: dtype.name(),
                    });
                }
            };
            r.map_err(|e| corrupt(&self.path, key, e))
        })?;
        self.check_count(key, &shape, values.len())?;
        Ok((values, shape, dtype))
    }

    fn check_count(&self, key: &str, shape: &[usize], got: usize) -> Result<()> {
        let want: usize = shape.iter().product();
        if want != got {
            return Err(corrupt(
                &self.path,
                key,
                format!("shape {shape:?} needs {want} values but {got} were decoded"),
            ));
        }
        Ok(())
    }

    /// Reads a flag array as `bool`: HDF5/h5py booleans, integers (non-zero = true) and
    /// floats (non-zero = true; older files store terminals as float).
    pub(crate) fn read_bool(
        &self,
        key: &str,
        hint: &str,
    ) -> Result<(Vec<bool>, Vec<usize>, Dtype)> {
        let (shape, dtype) = self.info(key, hint)?;
        self.check_size(key, &shape, &dtype)?;
        let values: Vec<bool> = guard(&self.path, "HDF5", key, || {
            let ds = self.file.dataset(key).map_err(|e| corrupt(&self.path, key, e))?;
            let r = match dtype {
                Dtype::Bool | Dtype::Int { size: 1, .. } => {
                    ds.read_raw::<u8>().map(|v| v.into_iter().map(|b| b != 0).collect())
                }
                Dtype::Int { signed: false, .. } => {
                    ds.read_numeric_as::<u64>().map(|v| v.into_iter().map(|b| b != 0).collect())
                }
                Dtype::Int { signed: true, .. } => {
                    ds.read_numeric_as::<i64>().map(|v| v.into_iter().map(|b| b != 0).collect())
                }
                Dtype::F16 | Dtype::F32 | Dtype::F64 => {
                    ds.read_numeric_as::<f64>().map(|v| v.into_iter().map(|b| b != 0.0).collect())
                }
                _ => {
                    return Err(DataError::Dtype {
                        path: self.path.clone(),
                        key: key.to_string(),
                        expected: "bool (or an integer/float 0/1 flag)".into(),
                        found: dtype.name(),
                    });
                }
            };
            r.map_err(|e| corrupt(&self.path, key, e))
        })?;
        self.check_count(key, &shape, values.len())?;
        Ok((values, shape, dtype))
    }

    /// Reads any numeric array in its own element type.
    pub(crate) fn read_column(&self, key: &str) -> Result<(Column, Vec<usize>)> {
        let (shape, dtype) = self.info(key, "")?;
        self.check_size(key, &shape, &dtype)?;
        let col = guard(&self.path, "HDF5", key, || {
            let ds = self.file.dataset(key).map_err(|e| corrupt(&self.path, key, e))?;
            let c = match dtype {
                Dtype::F32 => ds.read_raw::<f32>().map(Column::F32),
                Dtype::F64 => ds.read_raw::<f64>().map(Column::F64),
                Dtype::F16 => ds.read_numeric_as::<f32>().map(Column::F32),
                Dtype::Bool => ds
                    .read_raw::<u8>()
                    .map(|v| Column::Bool(v.into_iter().map(|b| b != 0).collect())),
                Dtype::Int { size: 4, signed: true } => {
                    ds.read_numeric_as::<i32>().map(Column::I32)
                }
                Dtype::Int { signed: true, .. } => ds.read_numeric_as::<i64>().map(Column::I64),
                Dtype::Int { signed: false, .. } => ds.read_numeric_as::<u64>().map(Column::U64),
                Dtype::Text | Dtype::Other(_) => {
                    return Err(DataError::Dtype {
                        path: self.path.clone(),
                        key: key.to_string(),
                        expected: "a numeric or bool array".into(),
                        found: dtype.name(),
                    });
                }
            };
            c.map_err(|e| corrupt(&self.path, key, e))
        })?;
        self.check_count(key, &shape, col.len())?;
        Ok((col, shape))
    }

    /// Reads a metadata value: strings as text (the first element of a string array),
    /// everything numeric as a [`Column`].
    pub(crate) fn read_meta(&self, key: &str) -> Result<MetaValue> {
        let (shape, dtype) = self.info(key, "")?;
        if dtype == Dtype::Text {
            self.check_size(key, &shape, &dtype)?;
            let strings = guard(&self.path, "HDF5", key, || {
                let ds = self.file.dataset(key).map_err(|e| corrupt(&self.path, key, e))?;
                ds.read_strings_lossy().map_err(|e| corrupt(&self.path, key, e))
            })?;
            return Ok(MetaValue::Text(strings.into_iter().next().unwrap_or_default()));
        }
        let (data, shape) = self.read_column(key)?;
        Ok(MetaValue::Numeric { shape, data })
    }

    /// Reads an integer attribute of a group as `u64` (accepting int64 or uint64 storage).
    /// `Ok(None)` when the attribute is absent.
    pub(crate) fn group_attr_u64(&self, group: &str, attr: &str) -> Result<Option<u64>> {
        let key = format!("{group}@{attr}");
        guard(&self.path, "HDF5", &key, || {
            let g =
                self.file.root_group().group(group).map_err(|e| corrupt(&self.path, group, e))?;
            let names = g.attr_names().map_err(|e| corrupt(&self.path, &key, e))?;
            if !names.iter().any(|n| n == attr) {
                return Ok(None);
            }
            let a = g.attr(attr).map_err(|e| corrupt(&self.path, &key, e))?;
            let values = match a.read_numeric_as::<u64>() {
                Ok(v) => v,
                Err(first) => match a.read_numeric_as::<i64>() {
                    Ok(v) => {
                        return Err(DataError::Invalid {
                            path: self.path.clone(),
                            key: key.clone(),
                            detail: format!(
                                "expected a non-negative integer, found {:?}",
                                v.first()
                            ),
                        });
                    }
                    Err(_) => {
                        return Err(DataError::Dtype {
                            path: self.path.clone(),
                            key: key.clone(),
                            expected: "int64 or uint64".into(),
                            found: first.to_string(),
                        });
                    }
                },
            };
            match values.as_slice() {
                [v] => Ok(Some(*v)),
                other => Err(DataError::Invalid {
                    path: self.path.clone(),
                    key: key.clone(),
                    detail: format!("expected one integer, found {} values", other.len()),
                }),
            }
        })
    }
}
