//! `maple_rs.train`'s keyword arguments turned into the library's [`TrainSpec`]: the names of
//! `maple train`'s flags (`epochs`, `updates`, `rollout_batch`, `eval_episodes`, `eval_every`,
//! `checkpoint_every`, `models`, `maple_200`, `kind`, `dynamics_max_epochs`, `seed`,
//! `dynamics_seed`, `preset`, `reduced`, `config`, `set`) mean what the flags mean; any other
//! keyword is a key of the run config's `[settings]` table (`eval_max_steps=20`,
//! `mlp_hidden=[16]`, `**{"penalty.members": "all"}`), applied last like `--set`. Unknown names
//! and wrong types are `ValueError`s naming the key.

use std::path::PathBuf;

use maple_env::Task;
use maple_train::config::{self, Algo, DatasetKind, Preset, Scale};
use maple_train::offline::spec::TrainSpec;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::errors::value_error;

/// What `maple_rs.train` was asked besides the run's identity.
pub struct TrainCall {
    /// The run's choices.
    pub spec: TrainSpec,
    /// Stop (with a checkpoint) once this many epochs are done.
    pub until_epoch: Option<usize>,
    /// `ensemble_store=`: share fitted ensembles through this folder.
    pub ensemble_store: Option<std::path::PathBuf>,
    /// What to say while training.
    pub progress: Progress,
}

/// `maple_rs.train`'s `progress=`: log lines on `sys.stderr` (the default, or `True`), nothing
/// (`False`), or a callback `progress(epoch, metrics)` after every training epoch.
pub enum Progress {
    /// A line per fit epoch and per training epoch on `sys.stderr`.
    Print,
    /// Nothing.
    Off,
    /// The caller's callback (nothing printed).
    Callback(Py<PyAny>),
}

/// The algorithm named `name` (`mopo_loose` is accepted for `mopo-loose`).
pub fn algo(name: &str) -> PyResult<Algo> {
    Algo::from_name(&name.replace('_', "-")).ok_or_else(|| {
        let all: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
        value_error(format!("unknown algo {name:?}: expected one of {all:?}"))
    })
}

/// The task named `name`.
pub fn task(name: &str) -> PyResult<Task> {
    Task::parse(name).ok_or_else(|| {
        value_error(format!("unknown env {name:?}: expected hopper, halfcheetah or walker2d"))
    })
}

/// The call's spec from its positional arguments and keywords.
pub fn train_call(
    algo_name: &str,
    dataset: PathBuf,
    env: &str,
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<TrainCall> {
    let spec = TrainSpec::new(algo(algo_name)?, task(env)?, dataset);
    let mut call =
        TrainCall { spec, until_epoch: None, ensemble_store: None, progress: Progress::Print };
    let mut extra = Vec::new();
    if let Some(kw) = kwargs {
        for (k, v) in kw.iter() {
            let key: String = k.extract()?;
            if v.is_none() {
                continue; // `epochs=None` leaves the default, as an absent flag does
            }
            match key.as_str() {
                "until_epoch" => call.until_epoch = Some(count(&key, &v)?),
                "ensemble_store" => call.ensemble_store = Some(v.extract()?),
                "progress" => {
                    call.progress = if v.is_instance_of::<PyBool>() {
                        if v.extract::<bool>()? { Progress::Print } else { Progress::Off }
                    } else if v.is_callable() {
                        Progress::Callback(v.clone().unbind())
                    } else {
                        return Err(wrong(
                            &key,
                            "True, False or a callable progress(epoch, metrics)",
                            &v,
                        ));
                    };
                }
                _ => apply(&mut call.spec, &mut extra, &key, &v)?,
            }
        }
    }
    call.spec.overrides.extend(extra);
    Ok(call)
}

/// One keyword: a flag of `maple train` or a `[settings]` key (into `extra`).
fn apply(
    spec: &mut TrainSpec,
    extra: &mut Vec<(String, toml::Value)>,
    key: &str,
    v: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let f = &mut spec.flags;
    match key {
        "epochs" => f.epochs = Some(count(key, v)?),
        "updates" => f.updates = Some(count(key, v)?),
        "rollout_batch" => f.rollout_batch = Some(count(key, v)?),
        "eval_episodes" => f.eval_episodes = Some(count(key, v)?),
        "eval_every" => f.eval_every = Some(count(key, v)?),
        "checkpoint_every" => f.checkpoint_every = Some(count(key, v)?),
        "models" => spec.models = Some(count(key, v)?),
        "dynamics_max_epochs" => spec.dynamics_max_epochs = Some(count(key, v)?),
        "seed" => spec.seed = seed(key, v)?,
        "dynamics_seed" => spec.dynamics_seed = Some(seed(key, v)?),
        "reduced" => spec.reduced = flag(key, v)?,
        "maple_200" => {
            spec.scale = if flag(key, v)? { Scale::Maple200 } else { Scale::Maple20 };
        }
        "preset" => {
            spec.preset = match string(key, v)?.as_str() {
                "paper" => Preset::Paper,
                "official" => Preset::Official,
                other => {
                    return Err(value_error(format!(
                        "unknown preset {other:?}: expected \"paper\" or \"official\""
                    )));
                }
            };
        }
        "kind" => {
            let k = string(key, v)?;
            spec.kind = Some(DatasetKind::parse(&k).ok_or_else(|| {
                value_error(format!(
                    "unknown kind {k:?}: expected random, medium, medium-replay or medium-expert"
                ))
            })?);
        }
        "config" => {
            let path: PathBuf = v.extract().map_err(|_| wrong(key, "a path", v))?;
            let text = std::fs::read_to_string(&path)
                .map_err(|e| value_error(format!("config: reading {}: {e}", path.display())))?;
            spec.file = config::settings_from_toml(&text)
                .map_err(|e| value_error(format!("config: parsing {}: {e}", path.display())))?;
        }
        "set" => spec.overrides.extend(assignments(v)?),
        _ => extra.extend(setting(key, v)?),
    }
    Ok(())
}

/// A `[settings]` key's `(dotted key, value)` pairs: a dict value stands for its nested keys
/// (`penalty={"members": "all"}` is `penalty.members = "all"`).
fn setting(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<(String, toml::Value)>> {
    Ok(match toml_value(key, v)? {
        t @ toml::Value::Table(_) => config::flatten_settings(&t)
            .into_iter()
            .map(|(k, x)| (format!("{key}.{k}"), x))
            .collect(),
        leaf => vec![(key.to_string(), leaf)],
    })
}

/// `set`: a dict `{key: value}` or a list of `"key=value"` strings (TOML values, as `--set`).
fn assignments(v: &Bound<'_, PyAny>) -> PyResult<Vec<(String, toml::Value)>> {
    if let Ok(d) = v.cast::<PyDict>() {
        let mut out = Vec::new();
        for (k, x) in d.iter() {
            let key: String = k.extract().map_err(|_| wrong("set", "a dict with str keys", v))?;
            out.extend(setting(&key, &x)?);
        }
        return Ok(out);
    }
    let items: Vec<String> =
        v.extract().map_err(|_| wrong("set", "a dict or a list of \"key=value\" strings", v))?;
    items
        .iter()
        .map(|kv| config::setting_from_assignment(kv).map_err(|e| value_error(format!("set: {e}"))))
        .collect()
}

/// A non-negative integer.
fn count(key: &str, v: &Bound<'_, PyAny>) -> PyResult<usize> {
    if v.is_instance_of::<PyBool>() {
        return Err(wrong(key, "a non-negative int", v));
    }
    v.extract::<usize>().map_err(|_| wrong(key, "a non-negative int", v))
}

/// A seed: a non-negative integer below 2**64.
fn seed(key: &str, v: &Bound<'_, PyAny>) -> PyResult<u64> {
    if v.is_instance_of::<PyBool>() {
        return Err(wrong(key, "a non-negative int", v));
    }
    v.extract::<u64>().map_err(|_| wrong(key, "a non-negative int below 2**64", v))
}

/// A bool.
fn flag(key: &str, v: &Bound<'_, PyAny>) -> PyResult<bool> {
    v.cast::<PyBool>().map(|b| b.is_true()).map_err(|_| wrong(key, "a bool", v))
}

/// A str.
fn string(key: &str, v: &Bound<'_, PyAny>) -> PyResult<String> {
    v.extract::<String>().map_err(|_| wrong(key, "a str", v))
}

/// A Python value as the TOML value of a `[settings]` key: bool, int, float, str, and lists
/// or dicts of them.
pub fn toml_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if let Ok(b) = v.cast::<PyBool>() {
        return Ok(toml::Value::Boolean(b.is_true()));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v.extract().map_err(|_| wrong(key, "an int that fits in 64 bits", v))?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut items = Vec::new();
        for x in v.try_iter()? {
            items.push(toml_value(key, &x?)?);
        }
        return Ok(toml::Value::Array(items));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            let name: String = k.extract().map_err(|_| wrong(key, "a dict with str keys", v))?;
            let value = toml_value(&format!("{key}.{name}"), &x)?;
            t.insert(name, value);
        }
        return Ok(toml::Value::Table(t));
    }
    Err(wrong(key, "a bool, int, float, str, or a list or dict of them", v))
}

/// `ValueError: <key> must be <what>, got <repr>`.
fn wrong(key: &str, what: &str, v: &Bound<'_, PyAny>) -> PyErr {
    let shown = v.repr().map(|r| r.to_string()).unwrap_or_else(|_| "?".into());
    value_error(format!("{key} must be {what}, got {shown}"))
}
