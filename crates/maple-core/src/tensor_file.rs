//! Training-state files: safetensors files of named `f32` tensors plus string metadata, written
//! streaming and atomically, with a 64-bit integrity digest, and read back streaming.
//!
//! The layout is plain safetensors (8-byte little-endian header length, a JSON header padded
//! with spaces to a multiple of 8, raw little-endian data), so `safetensors.safe_open` opens
//! these files too. On top of it:
//! * metadata [`FORMAT_KEY`] = [`FORMAT_VERSION`] and [`KIND_KEY`] = what the file holds (e.g.
//!   `"sequence_pool"`), so a file of the wrong kind is refused with a clear message;
//! * metadata [`DIGEST_KEY`]: a digest over the other metadata, every tensor's name, shape and
//!   offsets, and the data bytes. [`TensorFile::open`] recomputes it, so a truncated file, a
//!   flipped byte or an edited header is an error, never silently wrong numbers.
//!
//! Writing does not copy the tensors (they are borrowed and converted in 1 MiB pieces); reading
//! goes straight into the caller's buffers ([`TensorFile::read_into`]). Large pools can be
//! saved and restored without holding a second copy in memory.
//!
//! ```
//! use maple_core::tensor_file::{TensorFile, TensorFileWriter};
//! let dir = std::env::temp_dir().join(format!("maple-core-tf-doc-{}", std::process::id()));
//! let path = dir.join("state.safetensors");
//! let xs = [1.0f32, -2.5, 3.25, 0.0, 7.0, 1e-30];
//! let mut w = TensorFileWriter::new("example");
//! w.tensor("xs", &[2, 3], &xs).meta("epoch", "4");
//! w.write(&path)?;
//!
//! let mut f = TensorFile::open(&path)?;
//! f.expect_kind("example")?;
//! assert_eq!(f.parse::<u64>("epoch")?, 4);
//! let mut back = [0.0f32; 6];
//! f.read_into("xs", &[2, 3], &mut back)?;
//! assert_eq!(back, xs);
//! # std::fs::remove_dir_all(&dir).ok();
//! # Ok::<(), maple_core::tensor_file::TensorFileError>(())
//! ```

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, Metadata};

use crate::Rng;

/// Metadata key of the file-format version.
pub const FORMAT_KEY: &str = "maple_tensor_file";
/// Current version of the format.
pub const FORMAT_VERSION: &str = "1";
/// Metadata key naming what the file holds (`"context_sac_state"`, `"sequence_pool"`, ...).
pub const KIND_KEY: &str = "maple_kind";
/// Metadata key of the integrity digest (16 hex digits).
pub const DIGEST_KEY: &str = "maple_digest";

/// Largest accepted JSON header (the safetensors crate's own limit).
const MAX_HEADER: u64 = 100_000_000;
/// Bytes converted or read per piece.
const PIECE: usize = 1 << 20;

/// A training-state file could not be written, read, or does not hold what is expected. The
/// message names the file and says what is wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {reason}", path = .path.display())]
pub struct TensorFileError {
    /// The file.
    pub path: PathBuf,
    /// What went wrong: an I/O failure, a damaged file, a missing or mismatched entry.
    pub reason: String,
}

impl TensorFileError {
    /// An error about `path`.
    pub fn new(path: &Path, reason: impl Into<String>) -> Self {
        TensorFileError { path: path.to_path_buf(), reason: reason.into() }
    }
}

/// A streaming 64-bit digest (not cryptographic): each 8-byte little-endian word is mixed in by
/// a bijection of the running state, so changing any single word always changes the result.
/// Also usable to fingerprint data (e.g. which dataset a pool was built from).
#[derive(Clone, Debug)]
pub struct Digest {
    h: u64,
    pending: [u8; 8],
    npending: usize,
    total: u64,
}

impl Default for Digest {
    fn default() -> Self {
        Self::new()
    }
}

impl Digest {
    const K: u64 = 0x9E37_79B9_7F4A_7C15;

    /// A fresh digest.
    pub fn new() -> Self {
        Digest { h: 0x243F_6A88_85A3_08D3, pending: [0; 8], npending: 0, total: 0 }
    }

    #[inline]
    fn word(&mut self, w: u64) {
        self.h = (self.h ^ w).wrapping_mul(Self::K).rotate_left(29);
    }

    /// Mixes in `bytes`.
    pub fn update(&mut self, mut bytes: &[u8]) {
        self.total += bytes.len() as u64;
        if self.npending > 0 {
            let take = (8 - self.npending).min(bytes.len());
            self.pending[self.npending..self.npending + take].copy_from_slice(&bytes[..take]);
            self.npending += take;
            bytes = &bytes[take..];
            if self.npending < 8 {
                return;
            }
            self.word(u64::from_le_bytes(self.pending));
            self.npending = 0;
        }
        let mut words = bytes.chunks_exact(8);
        for c in &mut words {
            self.word(u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]));
        }
        let rest = words.remainder();
        self.pending[..rest.len()].copy_from_slice(rest);
        self.npending = rest.len();
    }

    /// Mixes in a length or count (as 8 little-endian bytes).
    pub fn update_u64(&mut self, x: u64) {
        self.update(&x.to_le_bytes());
    }

    /// Mixes in `xs` as little-endian bytes (the same as `update` on their bytes).
    pub fn update_f32(&mut self, xs: &[f32]) {
        let mut buf = [0u8; 4096];
        for chunk in xs.chunks(buf.len() / 4) {
            for (b, x) in buf.chunks_exact_mut(4).zip(chunk) {
                b.copy_from_slice(&x.to_le_bytes());
            }
            self.update(&buf[..chunk.len() * 4]);
        }
    }

    /// The digest of everything mixed in.
    pub fn finish(&self) -> u64 {
        let mut d = self.clone();
        if d.npending > 0 {
            let mut last = [0u8; 8];
            last[..d.npending].copy_from_slice(&d.pending[..d.npending]);
            d.word(u64::from_le_bytes(last));
        }
        d.word(d.total);
        // SplitMix64's finaliser, for avalanche.
        let mut z = d.h;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// `s` with its length in front (so concatenations are unambiguous).
fn digest_str(d: &mut Digest, s: &str) {
    d.update_u64(s.len() as u64);
    d.update(s.as_bytes());
}

/// The digest of everything in a file but the data: metadata (sorted, without the digest) and
/// every tensor's name, shape and byte offsets (sorted by name).
fn digest_header<'a>(
    metadata: &BTreeMap<String, String>,
    tensors: impl Iterator<Item = (&'a str, &'a [usize], (usize, usize))>,
) -> Digest {
    let mut d = Digest::new();
    let meta: Vec<_> = metadata.iter().filter(|(k, _)| k.as_str() != DIGEST_KEY).collect();
    d.update_u64(meta.len() as u64);
    for (k, v) in meta {
        digest_str(&mut d, k);
        digest_str(&mut d, v);
    }
    let mut ts: Vec<_> = tensors.collect();
    ts.sort_by(|a, b| a.0.cmp(b.0));
    d.update_u64(ts.len() as u64);
    for (name, shape, (lo, hi)) in ts {
        digest_str(&mut d, name);
        d.update_u64(shape.len() as u64);
        shape.iter().for_each(|&s| d.update_u64(s as u64));
        d.update_u64(lo as u64);
        d.update_u64(hi as u64);
    }
    d
}

/// Encodes a generator's state as 64 hex digits (for metadata).
pub fn rng_to_hex(rng: &Rng) -> String {
    rng.state().iter().map(|w| format!("{w:016x}")).collect()
}

/// Decodes [`rng_to_hex`]'s output; `None` unless it is exactly 64 hex digits.
pub fn rng_from_hex(s: &str) -> Option<Rng> {
    if s.len() != 64 || !s.is_ascii() {
        return None;
    }
    let mut st = [0u64; 4];
    for (i, w) in st.iter_mut().enumerate() {
        *w = u64::from_str_radix(&s[16 * i..16 * (i + 1)], 16).ok()?;
    }
    Some(Rng::from_state(st))
}

/// Collects named `f32` tensors (borrowed, not copied) and metadata, then writes them as one
/// file with [`TensorFileWriter::write`].
#[derive(Clone, Debug)]
pub struct TensorFileWriter<'a> {
    tensors: BTreeMap<String, (Vec<usize>, Cow<'a, [f32]>)>,
    metadata: BTreeMap<String, String>,
    /// Reserved metadata keys the caller tried to set (reported by `write`).
    refused: Vec<String>,
}

impl<'a> TensorFileWriter<'a> {
    /// An empty file of kind `kind` (stored under [`KIND_KEY`]).
    pub fn new(kind: &str) -> Self {
        let mut metadata = BTreeMap::new();
        metadata.insert(FORMAT_KEY.to_string(), FORMAT_VERSION.to_string());
        metadata.insert(KIND_KEY.to_string(), kind.to_string());
        TensorFileWriter { tensors: BTreeMap::new(), metadata, refused: Vec::new() }
    }

    /// Adds (or replaces) tensor `name` of `shape` borrowing `values` (row-major). A shape whose
    /// product is not `values.len()` makes [`TensorFileWriter::write`] fail.
    pub fn tensor(
        &mut self,
        name: impl Into<String>,
        shape: &[usize],
        values: &'a [f32],
    ) -> &mut Self {
        self.tensors.insert(name.into(), (shape.to_vec(), Cow::Borrowed(values)));
        self
    }

    /// Adds (or replaces) a small tensor the writer owns.
    pub fn tensor_owned(
        &mut self,
        name: impl Into<String>,
        shape: &[usize],
        values: Vec<f32>,
    ) -> &mut Self {
        self.tensors.insert(name.into(), (shape.to_vec(), Cow::Owned(values)));
        self
    }

    /// Adds (or replaces) a metadata entry. The reserved keys ([`FORMAT_KEY`], [`KIND_KEY`],
    /// [`DIGEST_KEY`]) are refused by [`TensorFileWriter::write`].
    pub fn meta(&mut self, key: impl Into<String>, value: impl Into<String>) -> &mut Self {
        let key = key.into();
        if [FORMAT_KEY, KIND_KEY, DIGEST_KEY].contains(&key.as_str()) {
            self.refused.push(key);
        } else {
            self.metadata.insert(key, value.into());
        }
        self
    }

    /// Adds a generator's exact state under `key` (see [`TensorFile::rng`]).
    pub fn rng(&mut self, key: impl Into<String>, rng: &Rng) -> &mut Self {
        self.meta(key, rng_to_hex(rng))
    }

    /// Writes the file atomically ([`crate::atomic_write_with`]: temporary sibling, fsync,
    /// rename), streaming the tensors in pieces.
    pub fn write(&self, path: &Path) -> Result<(), TensorFileError> {
        let err = |reason: String| TensorFileError::new(path, reason);
        if let Some(k) = self.refused.first() {
            return Err(err(format!("metadata key {k} is reserved")));
        }
        // Offsets in name order.
        let mut offsets = Vec::with_capacity(self.tensors.len());
        let mut at = 0usize;
        for (name, (shape, values)) in &self.tensors {
            let n = shape.iter().try_fold(1usize, |a, &s| a.checked_mul(s));
            if n != Some(values.len()) {
                return Err(err(format!(
                    "tensor {name}: shape {shape:?} does not hold {} values",
                    values.len()
                )));
            }
            offsets.push((at, at + 4 * values.len()));
            at += 4 * values.len();
        }
        let mut d = digest_header(
            &self.metadata,
            self.tensors.iter().zip(&offsets).map(|((k, (s, _)), &o)| (k.as_str(), &s[..], o)),
        );
        for (_, values) in self.tensors.values() {
            d.update_f32(values);
        }
        let mut meta = self.metadata.clone();
        meta.insert(DIGEST_KEY.to_string(), format!("{:016x}", d.finish()));
        // The header: serde_json's maps are sorted, so the bytes are deterministic.
        let mut header = serde_json::Map::new();
        header.insert(
            "__metadata__".into(),
            serde_json::to_value(&meta).map_err(|e| err(e.to_string()))?,
        );
        for ((name, (shape, _)), &(lo, hi)) in self.tensors.iter().zip(&offsets) {
            header.insert(
                name.clone(),
                serde_json::json!({ "dtype": "F32", "shape": shape, "data_offsets": [lo, hi] }),
            );
        }
        let mut hbytes = serde_json::to_vec(&header).map_err(|e| err(e.to_string()))?;
        hbytes.resize(hbytes.len().next_multiple_of(8), b' ');
        crate::atomic_write_with(path, |w| {
            w.write_all(&(hbytes.len() as u64).to_le_bytes())?;
            w.write_all(&hbytes)?;
            let mut buf = vec![0u8; PIECE];
            for (_, values) in self.tensors.values() {
                for chunk in values.chunks(PIECE / 4) {
                    for (b, x) in buf.chunks_exact_mut(4).zip(chunk) {
                        b.copy_from_slice(&x.to_le_bytes());
                    }
                    w.write_all(&buf[..chunk.len() * 4])?;
                }
            }
            Ok(())
        })
        .map_err(|e| err(format!("cannot write: {} {}: {}", e.op, e.path.display(), e.source)))
    }
}

/// The error for a file that is damaged or not a training-state file at all.
fn damaged(path: &Path, what: String) -> TensorFileError {
    TensorFileError::new(path, format!("damaged or not a training-state file: {what}"))
}

/// Reads the header length and the safetensors header that follows it.
fn read_header(
    file: &mut File,
    path: &Path,
    file_len: u64,
) -> Result<(u64, Metadata), TensorFileError> {
    let mut n8 = [0u8; 8];
    file.read_exact(&mut n8).map_err(|_| {
        damaged(path, format!("{file_len} bytes, shorter than a safetensors header"))
    })?;
    let n = u64::from_le_bytes(n8);
    if n > MAX_HEADER || n > file_len - 8 {
        return Err(damaged(
            path,
            format!("header length {n} does not fit a {file_len}-byte file"),
        ));
    }
    let mut hbytes = vec![0u8; n as usize];
    file.read_exact(&mut hbytes).map_err(|e| damaged(path, format!("reading the header: {e}")))?;
    let header: Metadata = std::str::from_utf8(&hbytes)
        .map_err(|e| damaged(path, format!("header is not UTF-8: {e}")))
        .and_then(|s| {
            serde_json::from_str(s).map_err(|e| damaged(path, format!("invalid header: {e}")))
        })?;
    Ok((n, header))
}

/// Refuses a file of another training-state format version, or an ordinary safetensors file.
fn check_format_version(
    path: &Path,
    metadata: &BTreeMap<String, String>,
) -> Result<(), TensorFileError> {
    match metadata.get(FORMAT_KEY) {
        Some(v) if v == FORMAT_VERSION => Ok(()),
        Some(v) => Err(TensorFileError::new(
            path,
            format!("training-state format version {v}, this build reads {FORMAT_VERSION}"),
        )),
        None => Err(TensorFileError::new(
            path,
            format!(
                "a safetensors file without {FORMAT_KEY} metadata: not a training-state \
                 file (an inference checkpoint written by `save` is read with `load`)"
            ),
        )),
    }
}

/// Recomputes the digest over the header's description and the `data_len` data bytes (read
/// from `file`, which stands at the data section) and compares it with the stored one.
fn verify_digest(
    file: &mut File,
    path: &Path,
    metadata: &BTreeMap<String, String>,
    tensors: &BTreeMap<String, Stored>,
    data_len: u64,
) -> Result<(), TensorFileError> {
    let stored =
        metadata.get(DIGEST_KEY).ok_or_else(|| damaged(path, format!("no {DIGEST_KEY}")))?;
    let mut d =
        digest_header(metadata, tensors.iter().map(|(k, (_, s, o))| (k.as_str(), &s[..], *o)));
    let mut buf = vec![0u8; PIECE];
    let mut left = data_len;
    while left > 0 {
        let k = left.min(PIECE as u64) as usize;
        file.read_exact(&mut buf[..k]).map_err(|e| damaged(path, format!("reading data: {e}")))?;
        d.update(&buf[..k]);
        left -= k as u64;
    }
    let found = format!("{:016x}", d.finish());
    if *stored != found {
        return Err(damaged(
            path,
            format!(
                "integrity digest mismatch (stored {stored}, content gives {found}): the file \
                 was modified or corrupted"
            ),
        ));
    }
    Ok(())
}

/// An opened, verified training-state file. Tensors are read on demand.
#[derive(Debug)]
pub struct TensorFile {
    path: PathBuf,
    file: File,
    /// Byte offset of the data section.
    data_start: u64,
    metadata: BTreeMap<String, String>,
    tensors: BTreeMap<String, Stored>,
}

/// Where a tensor lies: `(dtype, shape, byte offsets within the data section)`.
type Stored = (Dtype, Vec<usize>, (usize, usize));

impl TensorFile {
    /// Opens `path`, parses and validates the safetensors header (with the safetensors crate),
    /// checks the file length, the format version, and recomputes the digest over the whole
    /// file (one streaming pass). Any damage is an error naming the file.
    pub fn open(path: &Path) -> Result<Self, TensorFileError> {
        let err = |reason: String| TensorFileError::new(path, reason);
        let mut file = File::open(path).map_err(|e| err(format!("cannot open: {e}")))?;
        let file_len = file.metadata().map_err(|e| err(format!("cannot stat: {e}")))?.len();
        let (n, header) = read_header(&mut file, path, file_len)?;
        let data_len = header.data_len() as u64;
        if 8 + n + data_len != file_len {
            return Err(damaged(
                path,
                format!(
                    "the header describes {} bytes, the file has {file_len} (truncated?)",
                    8 + n + data_len
                ),
            ));
        }
        let metadata: BTreeMap<String, String> =
            header.metadata().clone().unwrap_or_default().into_iter().collect();
        check_format_version(path, &metadata)?;
        let tensors: BTreeMap<String, Stored> = header
            .tensors()
            .into_iter()
            .map(|(k, info)| (k, (info.dtype, info.shape.clone(), info.data_offsets)))
            .collect();
        verify_digest(&mut file, path, &metadata, &tensors, data_len)?;
        Ok(TensorFile { path: path.to_path_buf(), file, data_start: 8 + n, metadata, tensors })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// An error about this file.
    pub fn error(&self, reason: impl Into<String>) -> TensorFileError {
        TensorFileError::new(&self.path, reason)
    }

    /// What the file holds ([`KIND_KEY`]).
    pub fn kind(&self) -> &str {
        self.metadata.get(KIND_KEY).map(String::as_str).unwrap_or("")
    }

    /// Errors unless the file holds `kind`; the message names both kinds.
    pub fn expect_kind(&self, kind: &str) -> Result<(), TensorFileError> {
        if self.kind() == kind {
            Ok(())
        } else {
            Err(self.error(format!("holds a {:?} training state, expected {kind:?}", self.kind())))
        }
    }

    /// All metadata (including the reserved keys).
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// Metadata entry `key`; missing is an error.
    pub fn meta(&self, key: &str) -> Result<&str, TensorFileError> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| self.error(format!("missing metadata {key}")))
    }

    /// Metadata entry `key` parsed as `T`; missing or unparsable is an error.
    pub fn parse<T: std::str::FromStr>(&self, key: &str) -> Result<T, TensorFileError>
    where
        T::Err: std::fmt::Display,
    {
        let v = self.meta(key)?;
        v.parse().map_err(|e| self.error(format!("metadata {key} = {v:?}: {e}")))
    }

    /// The generator stored under `key` by [`TensorFileWriter::rng`].
    pub fn rng(&self, key: &str) -> Result<Rng, TensorFileError> {
        let v = self.meta(key)?;
        rng_from_hex(v)
            .ok_or_else(|| self.error(format!("metadata {key} = {v:?} is not a generator state")))
    }

    /// Tensor names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// The shape of tensor `name`, if present.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|t| &t.1[..])
    }

    /// Errors unless tensor `name` is present, `f32`, and of `shape`.
    pub fn check(&self, name: &str, shape: &[usize]) -> Result<(), TensorFileError> {
        let (dtype, found, _) =
            self.tensors.get(name).ok_or_else(|| self.error(format!("missing tensor {name}")))?;
        if *dtype != Dtype::F32 {
            return Err(self.error(format!("tensor {name}: dtype {dtype:?}, expected F32")));
        }
        if found != shape {
            return Err(
                self.error(format!("tensor {name} has shape {found:?}, expected {shape:?}"))
            );
        }
        Ok(())
    }

    /// Reads tensor `name`, which must have `shape`, into `out` (exactly `shape`'s product
    /// values).
    pub fn read_into(
        &mut self,
        name: &str,
        shape: &[usize],
        out: &mut [f32],
    ) -> Result<(), TensorFileError> {
        self.check(name, shape)?;
        let (lo, hi) = self.tensors[name].2;
        if hi - lo != 4 * out.len() {
            return Err(self.error(format!(
                "tensor {name}: {} values, the destination holds {}",
                (hi - lo) / 4,
                out.len()
            )));
        }
        let path = self.path.clone();
        let io_err = |e: io::Error| TensorFileError::new(&path, format!("reading {name}: {e}"));
        self.file.seek(SeekFrom::Start(self.data_start + lo as u64)).map_err(io_err)?;
        let mut buf = vec![0u8; PIECE.min(4 * out.len())];
        for chunk in out.chunks_mut(PIECE / 4) {
            let bytes = &mut buf[..chunk.len() * 4];
            self.file.read_exact(bytes).map_err(io_err)?;
            for (x, b) in chunk.iter_mut().zip(bytes.chunks_exact(4)) {
                *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
        }
        Ok(())
    }

    /// Reads tensor `name` (any shape): `(shape, values)`.
    pub fn read(&mut self, name: &str) -> Result<(Vec<usize>, Vec<f32>), TensorFileError> {
        let shape =
            self.shape(name).ok_or_else(|| self.error(format!("missing tensor {name}")))?.to_vec();
        let n = shape.iter().product();
        let mut out = vec![0.0f32; n];
        self.read_into(name, &shape, &mut out)?;
        Ok((shape, out))
    }
}

#[cfg(test)]
mod tests;
