//! The configuration of an offline run, resolved in the library for every caller (`maple
//! train`, `maple quickstart`, a Rust program):
//!
//! | module | what |
//! |---|---|
//! | [`settings`] | [`RunConfig`] in its typed parts ([`Schedule`], [`ModelRollouts`], [`SacSettings`], [`ContextSettings`]) and the two [`Preset`]s |
//! | [`algo`] | [`Algo`]: the offline algorithms by name |
//! | [`kind`] | [`DatasetKind`]: the D4RL dataset kinds that pick a table row |
//! | [`baselines`] | the comparison suite's settings ([`BaselineSettings`]) and tables ([`combo_row`], [`mobile_row`], [`baseline_config`]) |
//! | [`tables`] | MAPLE's per-task table ([`task_row`], [`Scale`]) and MOPO's ([`mopo_row`], [`mopo_config`]) |
//! | [`resolve`] | [`resolve_loop`]: preset → task row → reduced → file → flags → seed → overrides |
//! | [`dims`] | the data's and the ensemble's dimensions against the task |

pub mod algo;
pub mod baselines;
pub mod dims;
pub mod kind;
pub mod resolve;
pub mod settings;
pub mod tables;

pub use algo::{AgentKind, Algo};
pub use baselines::{
    BaselineSettings, CqlSettings, IqlInit, IqlSettings, MobileSettings, Td3BcSettings,
    baseline_config, combo_row, mobile_row,
};
pub use dims::{check_data_dims, check_dims};
pub use kind::DatasetKind;
pub use resolve::{
    Layers, LoopFlags, VARIBAD_BPTT_WINDOW, VARIBAD_HORIZON, flatten_settings, resolve_loop,
    setting_from_assignment, settings_from_toml, with_settings, without_maple_constraints,
};
pub use settings::{
    ContextSettings, ModelRollouts, Preset, REDUCED_FIT_EPOCHS, REDUCED_MEMBERS, RunConfig,
    SacSettings, Schedule,
};
pub use tables::{MOPO_MEMBERS, Scale, TaskRow, mopo_config, mopo_row, task_row};
