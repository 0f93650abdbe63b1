//! Checkpoints as safetensors files: named `f32` tensors plus string metadata (the run's config,
//! the format version, anything else the caller records), written atomically.
//!
//! safetensors is a plain, documented format (8-byte header length, a JSON header, raw
//! little-endian data) that PyTorch, JAX and NumPy users can open with `safetensors.safe_open`.

use crate::arena::ParamArena;
use crate::error::NnError;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Metadata key holding the engine's checkpoint format version.
pub const FORMAT_KEY: &str = "maple_nn_format";
/// Current checkpoint format version.
pub const FORMAT_VERSION: &str = "1";

/// A loaded checkpoint: tensors by name, and metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    /// `name → (shape, values)`.
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    /// String metadata (includes [`FORMAT_KEY`]).
    pub metadata: BTreeMap<String, String>,
}

impl Checkpoint {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a tensor.
    pub fn insert(&mut self, name: impl Into<String>, shape: &[usize], values: &[f32]) {
        debug_assert_eq!(shape.iter().product::<usize>(), values.len());
        self.tensors.insert(name.into(), (shape.to_vec(), values.to_vec()));
    }

    /// Adds every tensor of `arena`, each name prefixed with `prefix` (e.g. `"critic."`).
    pub fn insert_arena(&mut self, prefix: &str, arena: &ParamArena) {
        for e in arena.entries() {
            self.insert(format!("{prefix}{}", e.name), &e.shape, arena.view(e.slot));
        }
    }

    /// Copies this checkpoint's `prefix`-named tensors into `arena`; every tensor of the arena
    /// must be present with the same shape.
    pub fn load_arena(
        &self,
        prefix: &str,
        arena: &mut ParamArena,
        path: &Path,
    ) -> Result<(), NnError> {
        let entries = arena.entries().to_vec();
        for e in entries {
            let key = format!("{prefix}{}", e.name);
            let (shape, values) = self.tensors.get(&key).ok_or_else(|| NnError::Format {
                path: path.to_path_buf(),
                reason: format!("missing tensor {key}"),
            })?;
            if *shape != e.shape {
                return Err(NnError::Format {
                    path: path.to_path_buf(),
                    reason: format!(
                        "tensor {key}: expected shape {:?}, found {:?}",
                        e.shape, shape
                    ),
                });
            }
            arena.view_mut(e.slot).copy_from_slice(values);
        }
        Ok(())
    }

    /// Serialises to safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(k, (shape, v))| {
                (k.clone(), shape.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect())
            })
            .collect();
        let views: Vec<(String, TensorView<'_>)> = bytes
            .iter()
            .map(|(k, s, b)| {
                TensorView::new(Dtype::F32, s.clone(), b)
                    .map(|v| (k.clone(), v))
                    .map_err(|e| e.to_string())
            })
            .collect::<Result<_, _>>()?;
        let mut meta: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        meta.insert(FORMAT_KEY.into(), FORMAT_VERSION.into());
        let bytes = safetensors::tensor::serialize(views, Some(meta)).map_err(|e| e.to_string())?;
        canonical_header(bytes)
    }

    /// Writes the checkpoint atomically (temporary file, fsync, rename).
    pub fn save(&self, path: &Path) -> Result<(), NnError> {
        let bytes = self
            .to_bytes()
            .map_err(|reason| NnError::Format { path: path.to_path_buf(), reason })?;
        maple_core::atomic_write(path, &bytes)?;
        Ok(())
    }

    /// Reads a checkpoint; only `f32` tensors are accepted.
    pub fn load(path: &Path) -> Result<Self, NnError> {
        let bytes = std::fs::read(path)
            .map_err(|source| NnError::Read { path: path.to_path_buf(), source })?;
        let fmt = |reason: String| NnError::Format { path: path.to_path_buf(), reason };
        let st = SafeTensors::deserialize(&bytes)
            .map_err(|e| fmt(format!("not a safetensors file: {e}")))?;
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| fmt(e.to_string()))?;
        let mut out = Checkpoint::new();
        if let Some(m) = header.metadata() {
            out.metadata = m.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        }
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(fmt(format!("tensor {name}: expected F32, found {:?}", view.dtype())));
            }
            let values: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            out.tensors.insert(name, (view.shape().to_vec(), values));
        }
        Ok(out)
    }
}

/// Rewrites a safetensors header with its keys sorted (the `safetensors` crate writes the
/// metadata in hash-map order, which differs between processes), so the same checkpoint is the
/// same bytes every time. Offsets are relative to the data section, which is unchanged.
fn canonical_header(bytes: Vec<u8>) -> Result<Vec<u8>, String> {
    let bad = || "safetensors header out of bounds".to_string();
    let n =
        u64::from_le_bytes(bytes.get(..8).ok_or_else(bad)?.try_into().map_err(|_| bad())?) as usize;
    let header = bytes.get(8..8 + n).ok_or_else(bad)?;
    // serde_json's map is a BTreeMap (no `preserve_order`): keys come out sorted, nested too.
    let v: serde_json::Value = serde_json::from_slice(header).map_err(|e| e.to_string())?;
    let mut h = serde_json::to_vec(&v).map_err(|e| e.to_string())?;
    h.resize(h.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + h.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

#[cfg(test)]
mod tests;
