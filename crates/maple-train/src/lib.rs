//! `maple-train`: the experiments' training loops, built from `maple-env` environments and
//! `maple-agents` update rules.
//!
//! The crate reads in the order of an offline run: [`config`] resolves the settings,
//! [`offline::train_into`] inspects the run directory and [`offline::train_offline`] reads the
//! data and fits (or reuses) the ensemble, [`algos`] builds the algorithm, and [`run`] drives
//! its epochs. The layers import only downwards:
//! `offline` → `algos` → `run` → `config`, all of them over [`rollout`], [`eval`] and [`env`](mod@env)
//! (which take only [`config::Algo`] and the error type from above). The feature `mujoco` (on by
//! default) adds the MuJoCo simulation; without it everything here builds and runs on the
//! [`maple_env::probe::Drift`] probe.
//!
//! | module | what |
//! |---|---|
//! | [`config`] | [`config::RunConfig`] in typed parts, the presets, [`config::Algo`], the dataset kinds, MAPLE's and MOPO's per-task tables, the dimension checks, and [`config::resolve_loop`] (preset → task row → reduced → file → flags → seed → overrides) |
//! | [`run`] | the run driver every offline algorithm shares ([`run::drive`]): the [`run::Algorithm`] trait, the epoch loop, metrics, the divergence guard, the run directory, run identity, resume; it names no algorithm |
//! | [`algos`] | MAPLE and the plain-SAC algorithms (`mopo`, `mopo-loose`, `sac-offline`) on the driver; [`algos::build`] is the one place that turns an [`config::Algo`] into an algorithm |
//! | [`offline`] | the library entry point: dataset → trajectories → ensemble fitted or reused → resolve → build → run ([`offline::train_offline`]) |
//! | [`rollout`] | the model-rollout engine: `H`-step policy rollouts inside the dynamics ensemble into sequence-pool windows (penalty, clips, termination, member per trajectory or per step) |
//! | [`env`](mod@env) | the evaluation environment: [`env::EnvConfig`] (MuJoCo, or the drift probe of a task's shape) and the [`env::EvalEnvs`] trait the evaluation steps |
//! | [`context`] | Appendix F.5: the context `z` per step in the model with each member fixed (separability), and in deployment (perturbed dynamics, hidden-state disturbances) |
//! | [`eval`] | deterministic evaluation of any trained agent (context or plain SAC) in the real task, perturbed dynamics, D4RL score, run-directory reading and `eval.json` |
//! | [`export`] | a trained run's deterministic policy as an ONNX model (stateful step for MAPLE) |
//! | `online_sac` (feature `mujoco`) | online SAC on a MuJoCo task with periodic deterministic evaluation, and recorded policy rollouts (the behaviour data of `maple collect`) |
//! | [`treasure`] | Appendix B: PPO on Treasure Explorer (adaptable GRU policy vs conservative MLP policy), the exact optimal / probe-reduce references, and Theorem 1's terms |
//!
//! MAPLE on tiny synthetic Hopper-shaped data (a standing hopper drifting towards its posture),
//! with a tiny fitted ensemble, two epochs and a 20-step evaluation in the Hopper-shaped drift
//! probe (no MuJoCo needed) — the whole library path of a run:
//!
//! ```
//! use maple_data::{SegmentOptions, Transitions, segment};
//! use maple_dynamics::{DynamicsConfig, Silent, TrainingData, fit};
//! use maple_env::Task;
//! use maple_train::algos::{self, RunInputs};
//! use maple_train::config::{Algo, Layers, resolve_loop};
//! use maple_train::env::EnvConfig;
//! use maple_train::run::{Quiet, RunOptions, Status};
//!
//! // 8 trajectories of 20 steps: s' = 0.9·s + 0.1·pad(a) around (1.25, 0, …), reward 1 − |s₂|.
//! let (s_dim, a_dim) = (11, 3);
//! let mut rng = maple_core::Rng::new(0);
//! let (mut obs, mut act, mut next, mut rew) = (vec![], vec![], vec![], vec![]);
//! for _ in 0..8 {
//!     let mut s: Vec<f32> = (0..s_dim).map(|j| if j == 0 { 1.25 } else { 0.0 }).collect();
//!     for _ in 0..20 {
//!         let a: Vec<f32> = (0..a_dim).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
//!         let n: Vec<f32> = (0..s_dim).map(|j| 0.9 * s[j] + 0.1 * a[j % a_dim] + if j == 0 { 0.125 } else { 0.0 }).collect();
//!         obs.extend_from_slice(&s);
//!         act.extend_from_slice(&a);
//!         next.extend_from_slice(&n);
//!         rew.push(1.0 - s[2].abs());
//!         s = n;
//!     }
//! }
//! let n = rew.len();
//! let t = Transitions {
//!     obs_dim: s_dim,
//!     act_dim: a_dim,
//!     observations: obs,
//!     actions: act,
//!     next_observations: next,
//!     rewards: rew,
//!     terminals: vec![false; n],
//!     timeouts: (0..n).map(|i| i % 20 == 19).collect(),
//!     source_rows: (0..n).collect(),
//! };
//! let traj = segment(t, SegmentOptions::reference());
//! let dcfg = DynamicsConfig {
//!     members: 3,
//!     elites: 2,
//!     hidden_units: 8,
//!     hidden_layers: 2,
//!     hidden_decay: vec![2.5e-5, 5e-5],
//!     max_epochs: Some(2),
//!     ..DynamicsConfig::default()
//! };
//! let data = TrainingData::from_transitions(&traj.transitions, false)?;
//! let (ensemble, _) = fit(&data, &dcfg, &mut Silent)?;
//!
//! // The paper preset with Hopper's row, reduced, then tiny: 2 epochs of 5 updates.
//! let mut cfg = resolve_loop(Algo::Maple, Task::Hopper, &Layers { reduced: true, ..Layers::default() })?;
//! (cfg.schedule.updates_per_epoch, cfg.schedule.eval_episodes, cfg.schedule.eval_max_steps) = (5, 1, 20);
//! (cfg.model.rollout_batch, cfg.model.model_pool_rows, cfg.model.horizon) = (20, 200, 4);
//! (cfg.context.rnn_hidden, cfg.sac.mlp_hidden, cfg.sac.batch_rows) = (8, vec![16], 8);
//! let env = EnvConfig::drift_like(Task::Hopper); // EnvConfig::mujoco(Task::Hopper): the real task
//! let inputs = RunInputs {
//!     task: Task::Hopper,
//!     traj: &traj,
//!     ensemble: Some(&ensemble),
//!     env: &env,
//!     dataset: "synthetic",
//!     dynamics: Some(dcfg),
//!     mopo_kind: None,
//! };
//! let dir = std::env::temp_dir().join(format!("maple-train-doc-{}", std::process::id()));
//! let out = algos::train(Algo::Maple, &cfg, &inputs, &dir, &mut Quiet, &RunOptions::default())?;
//! assert_eq!((out.status, out.epochs_done), (Status::Finished, 2));
//! assert!(out.epochs.iter().all(|m| m.train.qf1_loss.is_finite()));
//! assert!(out.epochs[1].eval_return_mean > 0.0); // the drift probe pays ≈ 1 a step
//! assert!(dir.join("checkpoints/agent.safetensors").is_file());
//! std::fs::remove_dir_all(&dir)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Appendix B's Treasure Explorer references:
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
pub mod context;
pub mod env;
mod error;
pub mod eval;
pub mod export;
pub mod offline;
#[cfg(feature = "mujoco")]
pub mod online_sac;
pub mod rollout;
pub mod run;
pub mod store;
pub mod treasure;

pub use error::{RunError, TrainError};
