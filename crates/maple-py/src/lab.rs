//! `maple_rs.report`, `maple_rs.sweep_plan`, `maple_rs.sweep_cells`: the data behind `maple
//! report` and `maple sweep plan|report` ([`maple_lab`]), as plain dicts and lists for a
//! notebook or a data frame. Nothing is written or drawn.

use std::path::PathBuf;

use maple_lab::LabError;
use maple_lab::report::{self as lab_report, RunCurve};
use maple_lab::sweep::{SweepCells, SweepFile, plan};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::errors::maple_error;

/// A [`LabError`] as a `MapleError`.
fn lab_error(e: LabError) -> PyErr {
    maple_error(&e)
}

/// A TOML value as the Python value it reads as (tables as dicts).
fn py_value<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::String(s) => s.into_pyobject(py)?.into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => f.into_pyobject(py)?.into_any(),
        toml::Value::Boolean(b) => b.into_pyobject(py)?.to_owned().into_any(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        toml::Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(py_value(py, item)?)?;
            }
            list.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, item) in t {
                d.set_item(k, py_value(py, item)?)?;
            }
            d.into_any()
        }
    })
}

/// One run of a report group.
fn run_dict<'py>(py: Python<'py>, r: &RunCurve) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("dir", r.dir.to_string_lossy())?;
    d.set_item("seed", r.seed)?;
    d.set_item("epochs", r.epochs)?;
    d.set_item("scores", r.scores.clone())?;
    d.set_item("last", r.last())?;
    d.set_item("last_tenth", r.last_tenth())?;
    d.set_item("eval_score", r.eval_score)?;
    d.set_item("perturbed", r.perturbed.clone())?;
    d.set_item("last_row", r.last_row.clone())?;
    d.set_item("holdout_mse", r.holdout_mse)?;
    Ok(d)
}

/// The report of the run directories under `runs` (each a run directory or a folder searched
/// three levels deep), grouped as `maple report` groups them: by task, dataset, algorithm and
/// every resolved setting but the seed.
///
/// Returns a dict: `groups`, a list of dicts with `task`, `dataset` (the recorded path),
/// `label` (the algorithm, with the settings that tell the group apart: `maple [horizon=5]`),
/// `runs` (per run: `dir`, `seed`, `epochs`, `scores` as `(epoch, score)` pairs, `last`,
/// `last_tenth`, `eval_score`, `perturbed`, `last_row`, `holdout_mse`) and `curve` (per
/// epoch `(epoch, mean, std, runs)`); `skipped`, `(dir, why)` pairs; `data_scores`, the
/// behaviour data's normalised score per dataset path (`None` where unknown); `markdown`,
/// the report's body as `maple report` writes it (figure linked as `curves.png`).
/// Errors: `MapleError` (a path that is not a folder, a folder without run directories).
#[pyfunction]
pub fn report<'py>(py: Python<'py>, runs: Vec<PathBuf>) -> PyResult<Bound<'py, PyDict>> {
    let mut dirs = Vec::new();
    for p in &runs {
        lab_report::discover(p, std::path::Path::new(""), &mut dirs).map_err(lab_error)?;
    }
    dirs.sort();
    dirs.dedup();
    let c = py.detach(|| lab_report::collect(&dirs));
    let groups = PyList::empty(py);
    for ((task, dataset, label), rs) in &c.groups {
        let g = PyDict::new(py);
        g.set_item("task", task)?;
        g.set_item("dataset", dataset)?;
        g.set_item("label", label)?;
        let list = PyList::empty(py);
        for r in rs {
            list.append(run_dict(py, r)?)?;
        }
        g.set_item("runs", list)?;
        g.set_item("curve", lab_report::curve(rs))?;
        groups.append(g)?;
    }
    let d = PyDict::new(py);
    d.set_item("groups", groups)?;
    let skipped: Vec<(String, String)> =
        c.skipped.iter().map(|(p, why)| (p.to_string_lossy().into_owned(), why.clone())).collect();
    d.set_item("skipped", skipped)?;
    d.set_item("data_scores", c.data_scores.clone())?;
    d.set_item("markdown", lab_report::body(&c, std::path::Path::new("curves.png"), None, &runs))?;
    Ok(d)
}

/// Every run of the sweep file `file` and where it stands, as `maple sweep plan` lists them.
///
/// Returns a dict: `dir` (where the runs go), `runs` (per run: `id`, `dir`, `algo`, `state`
/// as `maple sweep plan` prints it, `epochs`, `epochs_done`, `label` — the varied keys — and
/// `values`, every key of the run's point with its value), `duplicates` (points that resolved
/// to a run listed already), `missing_data` (datasets that do not exist yet) and `ensembles`
/// (`(runs with a model, distinct ensembles)`).
/// Errors: `MapleError` (the file, a point that is not a valid request).
#[pyfunction]
pub fn sweep_plan<'py>(py: Python<'py>, file: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let p = py.detach(|| SweepFile::read(&file).and_then(|f| plan(&f))).map_err(lab_error)?;
    let runs = PyList::empty(py);
    for r in &p.runs {
        let d = PyDict::new(py);
        d.set_item("id", &r.id)?;
        d.set_item("dir", r.dir.to_string_lossy())?;
        d.set_item("algo", r.algo)?;
        d.set_item("state", r.state.describe(r.epochs))?;
        d.set_item("epochs", r.epochs)?;
        d.set_item("epochs_done", r.epochs_done)?;
        d.set_item("label", r.point.label())?;
        let values = PyDict::new(py);
        for (k, v) in &r.point.values {
            values.set_item(k, py_value(py, v)?)?;
        }
        d.set_item("values", values)?;
        runs.append(d)?;
    }
    let d = PyDict::new(py);
    d.set_item("dir", p.file.dir.to_string_lossy())?;
    d.set_item("runs", runs)?;
    d.set_item("duplicates", p.duplicates)?;
    d.set_item("missing_data", p.missing_data.clone())?;
    d.set_item("ensembles", p.ensembles)?;
    Ok(d)
}

/// The sweep's cells as `maple sweep report` tabulates them (Table 3): a task (the dataset's
/// label) and a setting, with the last evaluated epoch's score of each seed.
///
/// Returns a dict: `axes` (per setting axis: `key` and `values` as the file writes them),
/// `cells` (per cell: `task`, `setting` — each axis' key and written value —, `scores`,
/// `mean`, `standard_error` (`None` for one seed)), `left_out` (runs without an evaluated
/// epoch, `id (state)`) and `markdown` (the report's tables).
/// Errors: `MapleError` (the file, a point that is not a valid request).
#[pyfunction]
pub fn sweep_cells<'py>(py: Python<'py>, file: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let cells = py
        .detach(|| SweepFile::read(&file).and_then(|f| plan(&f)).map(|p| SweepCells::of(&p)))
        .map_err(lab_error)?;
    let axes = PyList::empty(py);
    for a in &cells.axes {
        let d = PyDict::new(py);
        d.set_item("key", &a.key)?;
        d.set_item("values", a.written.clone())?;
        axes.append(d)?;
    }
    let list = PyList::empty(py);
    for c in &cells.cells {
        let d = PyDict::new(py);
        d.set_item("task", &c.task)?;
        let setting = PyDict::new(py);
        for (a, &i) in cells.axes.iter().zip(&c.setting) {
            setting.set_item(&a.key, a.written(i))?;
        }
        d.set_item("setting", setting)?;
        d.set_item("scores", c.scores.clone())?;
        d.set_item("mean", c.mean())?;
        d.set_item("standard_error", c.standard_error())?;
        list.append(d)?;
    }
    let d = PyDict::new(py);
    d.set_item("axes", axes)?;
    d.set_item("cells", list)?;
    d.set_item("left_out", cells.left_out.clone())?;
    d.set_item("markdown", cells.tables())?;
    Ok(d)
}
