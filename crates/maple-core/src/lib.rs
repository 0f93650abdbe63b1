//! Shared foundations for every MAPLE crate: the project's explicit, seeded random-number
//! generator ([`Rng`]), crash-safe file writes ([`atomic_write`]) and training-state files
//! ([`tensor_file`]: streaming, digest-checked safetensors used to resume training bitwise) and
//! a protobuf writer ([`proto`]) for the TensorBoard and ONNX files, and the summary statistics
//! of every report ([`stats`]: mean, population std, standard error).
//!
//! Nothing here knows about networks, datasets or environments; every other crate may depend on
//! it. The generator is written here rather than taken from a crate so that a seed keeps giving
//! the same numbers whatever the dependency versions: reproducibility is a product feature.
//!
//! ```
//! use maple_core::Rng;
//! let mut a = Rng::new(7);
//! let mut b = Rng::new(7);
//! assert_eq!(a.next_u64(), b.next_u64());
//! let child = a.fork(3); // an independent stream, derived deterministically
//! # let _ = child;
//! ```
#![deny(missing_docs)]

mod fsio;
pub mod proto;
mod rng;
pub mod stats;
pub mod tensor_file;

pub use fsio::{FsError, atomic_write, atomic_write_with};
pub use rng::Rng;
