//! `maple_rs.train`'s keyword arguments turned into the library's [`TrainSpec`]: the names of
//! `maple train`'s flags (`epochs`, `updates`, `rollout_batch`, `eval_episodes`, `eval_every`,
//! `checkpoint_every`, `models`, `maple_200`, `kind`, `dynamics_max_epochs`, `seed`,
//! `dynamics_seed`, `preset`, `reduced`, `config`, `set`) go through [`TrainSpec::set`] — the
//! setter of a sweep file's keys too — and mean what the flags mean; any other keyword is a
//! key of the run config's `[settings]` table (`eval_max_steps=20`, `mlp_hidden=[16]`,
//! `**{"penalty.members": "all"}`), applied last like `--set`. Unknown names and wrong types
//! are `ValueError`s naming the key.

use std::path::PathBuf;

use maple_env::Task;
use maple_train::config::{self, Algo};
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

/// One keyword: a choice of [`TrainSpec::set`] (`maple train`'s flags, the same setter as a
/// sweep file's keys) or a `[settings]` key (into `extra`).
fn apply(
    spec: &mut TrainSpec,
    extra: &mut Vec<(String, toml::Value)>,
    key: &str,
    v: &Bound<'_, PyAny>,
) -> PyResult<()> {
    if !TrainSpec::is_key(key) {
        extra.extend(setting(key, v)?);
        return Ok(());
    }
    let value = if key == "config" {
        // A `str` or an `os.PathLike`.
        let path: PathBuf = v.extract().map_err(|_| wrong(key, "a path", v))?;
        toml::Value::String(path.to_string_lossy().into_owned())
    } else {
        toml_value(key, v)?
    };
    spec.set(key, &value).map_err(|e| value_error(e.to_string()))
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

/// A non-negative integer.
fn count(key: &str, v: &Bound<'_, PyAny>) -> PyResult<usize> {
    if v.is_instance_of::<PyBool>() {
        return Err(wrong(key, "a non-negative int", v));
    }
    v.extract::<usize>().map_err(|_| wrong(key, "a non-negative int", v))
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
