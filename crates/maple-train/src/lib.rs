//! `maple-train`: the experiments' training loops, built from `maple-env` environments and
//! `maple-agents` update rules.
//!
//! The crate reads in the order of an offline run: [`config`] resolves the settings,
//! [`offline::train_offline`] reads the data and fits (or reuses) the ensemble, [`algos`]
//! builds the algorithm, and [`run`] drives its epochs. The layers import only downwards:
//! `offline` → `algos` → `run` → `config`, all of them over [`rollout`] and [`eval`] (which take
//! only [`config::Algo`] and the error type from above).
//!
//! | module | what |
//! |---|---|
//! | [`config`] | [`config::RunConfig`] in typed parts, the presets, [`config::Algo`], the dataset kinds, MAPLE's and MOPO's per-task tables, the dimension checks, and [`config::resolve_loop`] (preset → task row → reduced → file → flags → seed → overrides) |
//! | [`run`] | the run driver every offline algorithm shares ([`run::drive`]): the [`run::Algorithm`] trait, the epoch loop, metrics, the divergence guard, the run directory, run identity, resume; it names no algorithm |
//! | [`algos`] | MAPLE and the plain-SAC algorithms (`mopo`, `mopo-loose`, `sac-offline`) on the driver; [`algos::build`] is the one place that turns an [`config::Algo`] into an algorithm |
//! | [`offline`] | the library entry point: dataset → trajectories → ensemble fitted or reused → resolve → build → run ([`offline::train_offline`]) |
//! | [`rollout`] | the model-rollout engine: `H`-step policy rollouts inside the dynamics ensemble into sequence-pool windows (penalty, clips, termination, member per trajectory or per step) |
//! | [`eval`] | deterministic evaluation of any trained agent (context or plain SAC) in the real task, perturbed dynamics, D4RL score, run-directory reading and `eval.json` |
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

pub mod algos;
pub mod config;
mod error;
pub mod eval;
pub mod offline;
pub mod online_sac;
pub mod rollout;
pub mod run;
pub mod treasure;

pub use error::{RunError, TrainError};
