//! Offline RL datasets for MAPLE: readers for D4RL HDF5 files (v0, v1, v2), Minari dataset
//! folders and NumPy `.npz` archives; a writer for the D4RL layout; the two next-observation
//! views (`qlearning_dataset`'s and the file's own); MAPLE's trajectory segmentation; episode
//! splitting; normalisers; and the report behind `maple inspect`.
//!
//! A [`Dataset`] keeps rows exactly as stored, in flat typed columns (`[N, S]` observations as
//! one `Vec<f32>`), with [`Provenance`] saying where each column came from. Nothing is dropped
//! on read: choose a [`NextObsView`] to get training [`Transitions`], then [`segment`] them
//! into trajectories. Every failure is a [`DataError`] naming the file, the key and what was
//! expected versus found; malformed files never panic. `docs/DATASETS.md` writes the rules
//! down.
//!
//! ```
//! use maple_data::{
//!     Columns, Dataset, NextObsView, Provenance, ReadOptions, SegmentOptions, read_d4rl,
//!     segment, write_d4rl,
//! };
//! // Two episodes of 3 steps, obs dim 2, action dim 1; the first ends in a terminal state.
//! let observations: Vec<f32> = (0..12).map(|x| x as f32).collect();
//! let cols = Columns {
//!     obs_dim: 2,
//!     act_dim: 1,
//!     observations,
//!     actions: vec![0.5; 6],
//!     rewards: vec![1.0; 6],
//!     terminals: vec![false, false, true, false, false, false],
//!     timeouts: vec![false; 6],
//!     ..Columns::default()
//! };
//! let data = Dataset::from_columns(cols, Provenance::in_memory(None))?;
//! let dir = std::env::temp_dir().join(format!("maple-data-doc-{}", std::process::id()));
//! let path = dir.join("toy-v0.hdf5");
//! write_d4rl(&path, &data, &Default::default())?;
//!
//! let back = read_d4rl(&path, &ReadOptions::default())?;
//! assert_eq!(back.observations(), data.observations());
//! let t = back.transitions(NextObsView::QLearning)?; // the last row is dropped
//! assert_eq!(t.len(), 5);
//! let traj = segment(t, SegmentOptions::reference());
//! assert_eq!(traj.count(), 2); // a new trajectory after the terminal row
//! assert_eq!(traj.transitions.next_observation(2), &[4.0, 5.0]); // terminal: own obs
//! # std::fs::remove_dir_all(&dir).ok();
//! # Ok::<(), maple_data::DataError>(())
//! ```
#![deny(missing_docs)]

mod d4rl;
mod dataset;
mod error;
mod h5;
mod inspect;
mod minari;
mod normalize;
mod npz;
pub mod pools;
mod scores;
mod segment;
mod views;

pub use d4rl::{ReadOptions, WriteOptions, read_d4rl, write_d4rl};
pub use dataset::{
    ArrayInfo, Column, Columns, Dataset, Episode, EpisodeEnd, EpisodeSpan, Format, InfoArray,
    MetaEntry, MetaValue, MinariEpisode, MinariInfo, MinariMetadata, NextObsOrigin, Provenance,
    TimeoutOrigin, Transition, count_timeouts,
};
pub use error::{DataError, Result};
pub use inspect::{
    EpisodeSummary, InspectReport, NonFiniteCount, ScoreSummary, Stats, detect_format, inspect,
    inspect_dataset, read_dataset,
};
pub use minari::read_minari;
pub use normalize::{MIN_STD, Normalizer, NormalizerError};
pub use npz::{NpzKeys, read_npz};
pub use pools::{
    ENV_POOL_HIDDEN_KIND, EXTRACTOR_INPUT_EXTRA, EnvPool, Extractor, PoolDims, PoolError,
    RolloutStarts, SEQUENCE_POOL_KIND, SequenceBatch, SequenceEncoder, SequencePool, sample_mixed,
};
pub use scores::{Task, normalized_score};
pub use segment::{SegmentOptions, TerminalNextObs, Trajectories, segment};
pub use views::{NextObsView, Transitions};
