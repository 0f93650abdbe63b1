//! The one error type of the crate. Every variant names the file, and where it applies the
//! key (HDF5 path, NPZ member, JSON field) and what was expected versus what was found.

use std::path::{Path, PathBuf};

/// A dataset could not be read, validated or written.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The path does not exist or cannot be opened.
    #[error("{path}: cannot open: {source}", path = .path.display())]
    Open {
        /// The file or folder.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
    /// The file's format could not be recognised (neither HDF5, NPZ, nor a Minari folder).
    #[error("{path}: unrecognised dataset format: {detail}", path = .path.display())]
    UnknownFormat {
        /// The file or folder.
        path: PathBuf,
        /// What was looked at and what was found.
        detail: String,
    },
    /// The file is damaged or not of the format it claims (truncated, bytes flipped, not HDF5,
    /// not a zip archive...). `key` is the object being read when it failed, or empty.
    #[error("{path}: corrupt or unreadable {format} file{at}: {detail}",
        path = .path.display(), at = at_key(.key))]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// "HDF5", "NPZ", "JSON".
        format: &'static str,
        /// The object being read, or empty when the file itself would not open.
        key: String,
        /// The underlying library's message.
        detail: String,
    },
    /// A required key is absent.
    #[error("{path}: missing key `{key}` ({hint})", path = .path.display())]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The key that was looked for.
        key: String,
        /// What the key is for, or which keys the file does have.
        hint: String,
    },
    /// An array has the wrong number of dimensions or the wrong width.
    #[error("{path}: `{key}` has shape {found:?}, expected {expected}", path = .path.display())]
    Shape {
        /// The file.
        path: PathBuf,
        /// The array.
        key: String,
        /// A description of the expected shape, e.g. "[N, 11] (N = len(observations))".
        expected: String,
        /// The shape found in the file.
        found: Vec<usize>,
    },
    /// An array has the wrong element type.
    #[error("{path}: `{key}` has dtype {found}, expected {expected}", path = .path.display())]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The array.
        key: String,
        /// The accepted dtypes.
        expected: String,
        /// The dtype found.
        found: String,
    },
    /// A numeric array holds NaN or infinite values.
    #[error(
        "{path}: `{key}` holds {count} non-finite value(s); first at row {row}, column {col}: \
         {value} (expected finite numbers; pass allow_non_finite to read anyway)",
        path = .path.display()
    )]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The array.
        key: String,
        /// How many values are NaN or ±inf.
        count: usize,
        /// Row of the first one.
        row: usize,
        /// Column of the first one.
        col: usize,
        /// The first one.
        value: f64,
    },
    /// The dataset has no transitions.
    #[error("{path}: the dataset is empty: {detail}", path = .path.display())]
    Empty {
        /// The file.
        path: PathBuf,
        /// Which array (or which folder) had nothing in it.
        detail: String,
    },
    /// A value is present and well-typed but not acceptable (a negative seed, a Minari episode
    /// whose `id` repeats, a metadata file that does not describe this data...).
    #[error("{path}: `{key}`: {detail}", path = .path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The key concerned.
        key: String,
        /// What was expected and what was found.
        detail: String,
    },
    /// Writing a dataset failed.
    #[error("{path}: cannot write dataset{at}: {detail}", path = .path.display(), at = at_key(.key))]
    Write {
        /// The file being written.
        path: PathBuf,
        /// The key being written, or empty.
        key: String,
        /// The underlying message.
        detail: String,
    },
}

fn at_key(key: &str) -> String {
    if key.is_empty() { String::new() } else { format!(" (reading `{key}`)") }
}

impl DataError {
    /// The file or folder the error is about.
    pub fn path(&self) -> &Path {
        match self {
            DataError::Open { path, .. }
            | DataError::UnknownFormat { path, .. }
            | DataError::Corrupt { path, .. }
            | DataError::MissingKey { path, .. }
            | DataError::Shape { path, .. }
            | DataError::Dtype { path, .. }
            | DataError::NonFinite { path, .. }
            | DataError::Empty { path, .. }
            | DataError::Invalid { path, .. }
            | DataError::Write { path, .. } => path,
        }
    }
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, DataError>;
