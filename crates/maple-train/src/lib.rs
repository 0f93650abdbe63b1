//! `maple-train`: the experiments' training loops, built from `maple-env` environments and
//! `maple-agents` update rules.
//!
//! | module | what |
//! |---|---|
//! | [`rollout`] | the model-rollout engine: `H`-step policy rollouts inside the dynamics ensemble into sequence-pool windows (penalty, clips, termination, member per trajectory or per step) |
//! | [`eval`] | deterministic evaluation of any trained agent (context or plain SAC) in the real task, perturbed dynamics, D4RL score, run-directory reading and `eval.json` |
//! | [`config`] | the loop settings resolved in one place for every caller: preset → task row (MAPLE's or MOPO's) → reduced → file → flags → seed → overrides |
//! | [`run`] | the run driver every offline algorithm shares: run directory (`config.toml`, `meta.json`, `metrics.csv`, checkpoints), the epoch schedule of Algorithm 1, the divergence guard, resume; the [`run::Algorithm`] trait |
//! | [`run_id`] | run identity: the run id from the request's hash, what an existing run directory holds (resume, finished, or a different run), the git revision and machine in `meta.json` |
//! | [`maple`] | MAPLE (Algorithm 1) on the driver, its config and presets (shared by every algorithm) |
//! | [`tasks`] | MAPLE's per-task table (H, λ, clip, epochs, bound scale) for MAPLE and MAPLE-200 under the paper and official presets |
//! | [`mopo`] | `mopo`, `mopo-loose` and `sac-offline` on the driver (plain SAC); MOPO's per-task table |
//! | [`offline`] | the library entry point of an offline run: dataset → trajectories → ensemble fitted or reused → the algorithm on the driver ([`offline::train_offline`]) |
//! | [`online_sac`] | online SAC on a MuJoCo task with periodic deterministic evaluation, and recorded policy rollouts (the behaviour data of `maple collect`) |
//! | [`treasure`] | Appendix B: PPO on Treasure Explorer (adaptable GRU policy vs conservative MLP policy), the exact optimal / probe-reduce references, and Theorem 1's terms |
//!
//! ```
//! use maple_env::treasure::{Dynamics, TreasureConfig};
//! use maple_train::treasure::exact;
//!
//! let cfg = TreasureConfig::default(); // ghost −1
//! let r = exact::References::compute(&cfg);
//! assert_eq!(r.optimal.mean, 20.0);
//! assert_eq!(r.probe_reduce.mean, 19.0);
//! assert_eq!(r.conservative.mean, 5.0);
//! assert_eq!(exact::probe_reduce_actions(&cfg, Dynamics::Ghost).len(), 5);
//! ```
#![deny(missing_docs)]

pub mod config;
mod error;
pub mod eval;
pub mod maple;
pub mod mopo;
pub mod offline;
pub mod online_sac;
pub mod rollout;
pub mod run;
pub mod run_id;
pub mod tasks;
pub mod treasure;

pub use error::TrainError;
