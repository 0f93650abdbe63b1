//! [`TrainSpec::set`]: a run's choices by name, the one setter behind a sweep file's keys and
//! `maple_rs.train`'s keywords (`maple train`'s clap flags fill the same fields). The names are
//! `maple train`'s long flags, hyphens and underscores alike ([`TrainSpec::KEYS`]); `set.KEY`
//! is one `[settings]` override, `set` a list of `KEY=VALUE` strings (or a table of
//! settings).

use std::path::PathBuf;

use maple_env::Task;

use crate::config::{self, Algo, DatasetKind, Preset, Scale};
use crate::error::RunError;
use crate::offline::spec::TrainSpec;

impl TrainSpec {
    /// The names [`TrainSpec::set`] takes (besides `set.KEY`), as `maple train` spells its
    /// flags.
    pub const KEYS: [&'static str; 19] = [
        "algo",
        "env",
        "dataset",
        "preset",
        "maple-200",
        "kind",
        "reduced",
        "epochs",
        "updates",
        "rollout-batch",
        "eval-episodes",
        "eval-every",
        "checkpoint-every",
        "models",
        "dynamics-max-epochs",
        "seed",
        "dynamics-seed",
        "config",
        "set",
    ];

    /// Whether `key` names a choice of [`TrainSpec::set`] (`set.KEY` included).
    pub fn is_key(key: &str) -> bool {
        let k = key.replace('_', "-");
        k.starts_with("set.") || TrainSpec::KEYS.contains(&k.as_str())
    }

    /// Sets the choice `key` (a [`TrainSpec::KEYS`] name, or `set.KEY`) to `value`; an
    /// error naming the key and what it takes when the name is unknown or the value is not
    /// of its kind.
    pub fn set(&mut self, key: &str, value: &toml::Value) -> Result<(), RunError> {
        let name = key.replace('_', "-");
        if let Some(setting) = key.strip_prefix("set.") {
            self.overrides.push((setting.to_string(), value.clone()));
            return Ok(());
        }
        let f = &mut self.flags;
        match name.as_str() {
            "algo" => self.algo = algo(key, value)?,
            "env" => self.task = task(key, value)?,
            "dataset" => self.dataset = PathBuf::from(string(key, value)?),
            "preset" => self.preset = preset(key, value)?,
            "maple-200" => {
                self.scale = if flag(key, value)? { Scale::Maple200 } else { Scale::Maple20 };
            }
            "kind" => self.kind = Some(kind(key, value)?),
            "reduced" => self.reduced = flag(key, value)?,
            "epochs" => f.epochs = Some(count(key, value)?),
            "updates" => f.updates = Some(count(key, value)?),
            "rollout-batch" => f.rollout_batch = Some(count(key, value)?),
            "eval-episodes" => f.eval_episodes = Some(count(key, value)?),
            "eval-every" => f.eval_every = Some(count(key, value)?),
            "checkpoint-every" => f.checkpoint_every = Some(count(key, value)?),
            "models" => self.models = Some(count(key, value)?),
            "dynamics-max-epochs" => self.dynamics_max_epochs = Some(count(key, value)?),
            "seed" => self.seed = seed(key, value)?,
            "dynamics-seed" => self.dynamics_seed = Some(seed(key, value)?),
            "config" => self.file = config_file(key, value)?,
            "set" => self.overrides.extend(assignments(value)?),
            _ => {
                return Err(bad(
                    key,
                    format!(
                        "unknown key `{key}`: expected one of {} or set.KEY",
                        TrainSpec::KEYS.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// An algorithm by its name.
fn algo(key: &str, value: &toml::Value) -> Result<Algo, RunError> {
    let s = string(key, value)?;
    Algo::from_name(&s).ok_or_else(|| {
        let all: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
        bad(key, format!("unknown algo {s:?}: expected one of {}", all.join(", ")))
    })
}

/// A MuJoCo task by its name.
fn task(key: &str, value: &toml::Value) -> Result<Task, RunError> {
    let s = string(key, value)?;
    Task::parse(&s).ok_or_else(|| {
        bad(key, format!("unknown env {s:?}: expected hopper, halfcheetah or walker2d"))
    })
}

/// `paper` or `official`.
fn preset(key: &str, value: &toml::Value) -> Result<Preset, RunError> {
    match string(key, value)?.as_str() {
        "paper" => Ok(Preset::Paper),
        "official" => Ok(Preset::Official),
        other => {
            Err(bad(key, format!("unknown preset {other:?}: expected \"paper\" or \"official\"")))
        }
    }
}

/// A D4RL dataset kind by its name.
fn kind(key: &str, value: &toml::Value) -> Result<DatasetKind, RunError> {
    let s = string(key, value)?;
    DatasetKind::parse(&s).ok_or_else(|| {
        bad(
            key,
            format!("unknown kind {s:?}: expected random, medium, medium-replay or medium-expert"),
        )
    })
}

/// The settings of a `--config` TOML file, read from the path `value`.
fn config_file(key: &str, value: &toml::Value) -> Result<Vec<(String, toml::Value)>, RunError> {
    let path = PathBuf::from(string(key, value)?);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| bad(key, format!("config: reading {}: {e}", path.display())))?;
    config::settings_from_toml(&text)
        .map_err(|e| bad(key, format!("config: parsing {}: {e}", path.display())))
}

fn bad(key: &str, reason: String) -> RunError {
    RunError::Setting { key: key.to_string(), reason }
}

fn wrong(key: &str, what: &str, v: &toml::Value) -> RunError {
    bad(key, format!("{key} must be {what}, got {v}"))
}

fn string(key: &str, v: &toml::Value) -> Result<String, RunError> {
    v.as_str().map(str::to_string).ok_or_else(|| wrong(key, "a string", v))
}

fn flag(key: &str, v: &toml::Value) -> Result<bool, RunError> {
    v.as_bool().ok_or_else(|| wrong(key, "a bool", v))
}

fn count(key: &str, v: &toml::Value) -> Result<usize, RunError> {
    v.as_integer()
        .and_then(|i| usize::try_from(i).ok())
        .ok_or_else(|| wrong(key, "a non-negative int", v))
}

fn seed(key: &str, v: &toml::Value) -> Result<u64, RunError> {
    v.as_integer()
        .and_then(|i| u64::try_from(i).ok())
        .ok_or_else(|| wrong(key, "a non-negative int", v))
}

/// `set`: one `KEY=VALUE` string, a list of them, or a table of settings (nested tables are
/// dotted keys).
fn assignments(v: &toml::Value) -> Result<Vec<(String, toml::Value)>, RunError> {
    match v {
        toml::Value::Table(_) => Ok(config::flatten_settings(v)),
        toml::Value::Array(items) => items.iter().map(assignment).collect(),
        other => Ok(vec![assignment(other)?]),
    }
}

fn assignment(v: &toml::Value) -> Result<(String, toml::Value), RunError> {
    let s = v
        .as_str()
        .ok_or_else(|| bad("set", format!("`set` holds `KEY=VALUE` strings, not {v}")))?;
    config::setting_from_assignment(s)
}

#[cfg(test)]
mod tests;
