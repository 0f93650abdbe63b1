//! The loop settings of a run, resolved in one place for every caller (`maple train`,
//! `maple quickstart`, a Rust program): the layers apply in this order, each over the last.
//!
//! 1. the preset ([`RunConfig::from_preset`]: `paper` or `official`);
//! 2. the task's row of MAPLE's table ([`task_row`]) for `maple` and `mopo-loose`, or MOPO's own
//!    row ([`mopo_config`]) for `mopo`, picked by the dataset kind; the comparison suite's
//!    settings and rows ([`baseline_config`]) for `td3bc`, `iql`, `cql`, `combo`, `mobile`;
//! 3. the reduced budget ([`RunConfig::reduced`]) when asked for;
//! 4. settings from a file (the `[settings]` keys of a `config.toml`), then the caller's flags
//!    ([`LoopFlags`]), then the seed, then one-off overrides (`--set key=value`), each a
//!    `(dotted key, TOML value)` pair checked against the config: an unknown key or a value of
//!    the wrong type is an error naming the key, never ignored.
//!
//! ```
//! use maple_env::Task;
//! use maple_train::config::{Algo, DatasetKind, Layers, resolve_loop};
//!
//! // halfcheetah-medium-expert under the paper preset: the table's λ = 4.0.
//! let layers = Layers { kind: Some(DatasetKind::MediumExpert), ..Layers::default() };
//! let cfg = resolve_loop(Algo::Maple, Task::HalfCheetah, &layers)?;
//! assert_eq!(cfg.model.lambda, 4.0);
//! # Ok::<(), maple_train::RunError>(())
//! ```

use maple_agents::context_sac::VaeConfig;
use maple_env::Task;

use crate::config::settings::SKIPPED_AT_DEFAULT;
use crate::config::{
    Algo, DatasetKind, Preset, RunConfig, Scale, baseline_config, mopo_config, task_row,
};
use crate::error::RunError;

/// The caller's explicit loop flags (`maple train --epochs` …), applied after the file.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LoopFlags {
    /// Epochs.
    pub epochs: Option<usize>,
    /// SAC updates per epoch.
    pub updates: Option<usize>,
    /// Model rollouts per epoch (the model pool grows to hold at least one epoch of them).
    pub rollout_batch: Option<usize>,
    /// Evaluation episodes per evaluation.
    pub eval_episodes: Option<usize>,
    /// Evaluate after every N epochs.
    pub eval_every: Option<usize>,
    /// Write a resume checkpoint every N epochs.
    pub checkpoint_every: Option<usize>,
}

/// Everything [`resolve_loop`] layers over the preset. `Layers::default()` is the paper preset,
/// MAPLE's 20-member table, no kind, full budget, no overrides, seed 88.
#[derive(Clone, Debug, PartialEq)]
pub struct Layers {
    /// The preset.
    pub preset: Preset,
    /// MAPLE (20 members) or MAPLE-200.
    pub scale: Scale,
    /// The dataset kind picking the per-task rows (needed for halfcheetah and for `mopo`).
    pub kind: Option<DatasetKind>,
    /// Start from the reduced budget.
    pub reduced: bool,
    /// Settings from a file, as [`settings_from_toml`] reads them.
    pub file: Vec<(String, toml::Value)>,
    /// The explicit flags.
    pub flags: LoopFlags,
    /// The run's seed.
    pub seed: u64,
    /// One-off overrides, applied last ([`setting_from_assignment`]).
    pub overrides: Vec<(String, toml::Value)>,
}

impl Default for Layers {
    fn default() -> Self {
        Layers {
            preset: Preset::Paper,
            scale: Scale::Maple20,
            kind: None,
            reduced: false,
            file: Vec::new(),
            flags: LoopFlags::default(),
            seed: RunConfig::paper().schedule.seed,
            overrides: Vec::new(),
        }
    }
}

/// `varibad`'s rollout horizon in the learned models: whole episodes of the D4RL locomotion
/// tasks (their time limit, 1000 steps) — VariBAD rolls out complete BAMDP episodes, it has no
/// truncated horizon.
pub const VARIBAD_HORIZON: usize = 1000;

/// `varibad`'s window of truncated back-propagation through time: 50 steps, VariBAD's own
/// `tbptt_stepsize` (and ELBO subsampling `vae_subsample_elbos`) on its MuJoCo tasks. A
/// [`VARIBAD_HORIZON`]-step rollout is stored as 20 windows, each with both extractors' hidden
/// states at its first step.
pub const VARIBAD_BPTT_WINDOW: usize = 50;

/// `varibad` (Table 2's column): the learner of `varibad-maple` without MAPLE's
/// conservatism — no penalty (λ = 0), untruncated rollouts of [`VARIBAD_HORIZON`] steps
/// instead of the task row's `H`, stored and back-propagated in windows of
/// [`VARIBAD_BPTT_WINDOW`], no clip of the model rewards to the data's range and therefore no
/// clip of the Bellman targets to `[r_min, r_max]/(1 − γ)` ([`crate::algos`] sets those bounds
/// only for a clipped reward) — and VariBAD's encoder input, `(s_t, a_{t−1}, r_{t−1})`
/// (`reward_input`). The budget stays MAPLE's: rollouts per epoch scaled by
/// `H / VARIBAD_HORIZON` (as many model steps per epoch) and the pool's windows by
/// `H / VARIBAD_BPTT_WINDOW` (it holds as many steps, so the same memory). The state clip and
/// the termination rule stay: they keep imagined states finite rather than near the data.
pub fn without_maple_constraints(mut cfg: RunConfig) -> RunConfig {
    let h = cfg.model.horizon;
    let (long, window) = (VARIBAD_HORIZON.max(h), VARIBAD_BPTT_WINDOW.min(VARIBAD_HORIZON.max(h)));
    cfg.model.lambda = 0.0;
    cfg.model.reward_clip = crate::rollout::RewardClip::None;
    cfg.model.horizon = long;
    cfg.model.bptt_window = Some(window);
    cfg.context.reward_input = true;
    cfg.model.rollout_batch = (cfg.model.rollout_batch * h).div_ceil(long);
    cfg.model.model_pool_rows = (cfg.model.model_pool_rows * h).div_ceil(window);
    cfg
}

/// Layer 2: `cfg` with `algo`'s per-task row (MAPLE's table, MOPO's, or the comparison
/// suite's settings and rows); an error when the row needs a dataset kind that is unknown.
fn with_algorithm_row(
    algo: Algo,
    task: Task,
    l: &Layers,
    cfg: RunConfig,
) -> Result<RunConfig, RunError> {
    let needs_kind = |why: &'static str| {
        l.kind.ok_or(RunError::Config { field: "dataset kind", value: "unknown".into(), why })
    };
    Ok(match algo {
        // MOPO-loose shares MAPLE's constraints, so MAPLE's row; so do the VariBAD pair.
        Algo::Maple | Algo::MopoLoose | Algo::VaribadMaple | Algo::Varibad => {
            cfg.with_task_row(task_row(l.preset, l.scale, task, l.kind)?)
        }
        Algo::Mopo => {
            let kind = needs_kind(
                "MOPO's per-task row needs the dataset kind (random, medium, \
                 medium-replay or medium-expert)",
            )?;
            mopo_config(&cfg, task, kind)
        }
        Algo::Combo | Algo::Mobile => {
            let kind = needs_kind(
                "COMBO's and MOBILE's per-task rows need the dataset kind (random, medium, \
                 medium-replay or medium-expert)",
            )?;
            baseline_config(algo, &cfg, task, Some(kind))
        }
        Algo::Td3Bc | Algo::Iql | Algo::Cql => baseline_config(algo, &cfg, task, None),
        Algo::SacOffline => cfg,
    })
}

/// The resolved loop settings of `algo` on `task` (see the module docs for the order; the
/// VariBAD pair add their auxiliary task after the row, and `varibad` drops MAPLE's
/// constraints after the reduced budget: [`without_maple_constraints`]).
pub fn resolve_loop(algo: Algo, task: Task, l: &Layers) -> Result<RunConfig, RunError> {
    let mut cfg = with_algorithm_row(algo, task, l, RunConfig::from_preset(l.preset))?;
    // VariBAD-MAPLE: the official code's auxiliary task; VariBAD: VariBAD's own.
    match algo {
        Algo::VaribadMaple => cfg.context.vae = Some(VaeConfig::default()),
        Algo::Varibad => cfg.context.vae = Some(VaeConfig::varibad()),
        _ => {}
    }
    if l.reduced {
        cfg = cfg.reduced();
    }
    if algo == Algo::Varibad {
        cfg = without_maple_constraints(cfg);
    }
    cfg = with_settings(cfg, &l.file)?;
    let f = &l.flags;
    if let Some(v) = f.epochs {
        cfg.schedule.epochs = v;
    }
    if let Some(v) = f.updates {
        cfg.schedule.updates_per_epoch = v;
    }
    if let Some(v) = f.rollout_batch {
        cfg.model.rollout_batch = v;
        cfg.model.model_pool_rows =
            cfg.model.model_pool_rows.max(v * cfg.model.windows_per_rollout());
    }
    if let Some(v) = f.eval_episodes {
        cfg.schedule.eval_episodes = v;
    }
    if let Some(v) = f.eval_every {
        cfg.schedule.eval_every = v;
    }
    if let Some(v) = f.checkpoint_every {
        cfg.schedule.checkpoint_every = v;
    }
    cfg.schedule.seed = l.seed;
    with_settings(cfg, &l.overrides)
}

/// The `(dotted key, value)` pairs of a TOML text of `[settings]` keys (nested tables become
/// dotted keys, e.g. `penalty.members`).
pub fn settings_from_toml(text: &str) -> Result<Vec<(String, toml::Value)>, RunError> {
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| RunError::Setting {
        key: String::new(),
        reason: format!("not a TOML table: {e}"),
    })?;
    Ok(flatten_settings(&toml::Value::Table(table)))
}

/// The `(dotted key, leaf value)` pairs of a TOML tree (`penalty.members = "all"`).
pub fn flatten_settings(v: &toml::Value) -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    flatten("", v, &mut out);
    out
}

/// One `key=value` assignment; the value in TOML syntax (number, boolean, array, quoted
/// string), a bare word being a string.
pub fn setting_from_assignment(kv: &str) -> Result<(String, toml::Value), RunError> {
    let Some((k, v)) = kv.split_once('=') else {
        return Err(RunError::Setting {
            key: kv.into(),
            reason: format!("{kv:?}: expected KEY=VALUE"),
        });
    };
    let (k, v) = (k.trim(), v.trim());
    let value = format!("x = {v}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("x"))
        .unwrap_or_else(|| toml::Value::String(v.to_string()));
    Ok((k.to_string(), value))
}

/// `(dotted key, leaf value)` pairs of a TOML tree.
fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<(String, toml::Value)>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, v, out);
            }
        }
        leaf => out.push((prefix.to_string(), leaf.clone())),
    }
}

/// `cfg` with each `(dotted key, value)` replaced. A key the config does not have, or a value
/// of the wrong type, is an error naming the key.
pub fn with_settings(
    cfg: RunConfig,
    pairs: &[(String, toml::Value)],
) -> Result<RunConfig, RunError> {
    if pairs.is_empty() {
        return Ok(cfg);
    }
    let mut root = toml::Value::try_from(&cfg).map_err(|e| RunError::Setting {
        key: String::new(),
        reason: format!("serialising the loop config: {e}"),
    })?;
    for (key, value) in pairs {
        // Settings left out of the table at their default (see `SKIPPED_AT_DEFAULT`) are put
        // back so they can be set.
        if let Some(t) = root.as_table_mut()
            && SKIPPED_AT_DEFAULT.contains(&key.as_str())
            && !t.contains_key(key)
        {
            t.insert(key.clone(), value.clone());
        }
        let mut at = &mut root;
        for part in key.split('.') {
            at = at.as_table_mut().and_then(|t| t.get_mut(part)).ok_or_else(|| {
                RunError::Setting {
                    key: key.clone(),
                    reason: format!(
                        "unknown setting {key:?} (see the [settings] table of a run's config.toml)"
                    ),
                }
            })?;
        }
        *at = match (&*at, value) {
            // `penalty_clip = 20` for a float field.
            (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(*i as f64),
            _ => value.clone(),
        };
    }
    let keys = pairs.iter().map(|p| p.0.as_str()).collect::<Vec<_>>().join(", ");
    root.try_into().map_err(|e: toml::de::Error| RunError::Setting {
        reason: format!("invalid setting among {keys}: {e}"),
        key: keys,
    })
}

#[cfg(test)]
mod tests;
