//! `maple_rs`, the Python package of maple-rs (built by maturin from `pyproject.toml`; see
//! docs/PYTHON.md): a finished run's policy acting on NumPy observations ([`policy`]), the
//! datasets `maple train` reads ([`dataset`]), training through the library entry point of
//! `maple train` ([`train`]), the Rust evaluation with an optional per-step record
//! ([`evaluate`]), and run reports and sweep plans as data ([`lab`]).
//!
//! | module | what |
//! |---|---|
//! | [`policy`] | `Policy`, `load_policy`: the Python face of [`actor`] |
//! | [`actor`] | the acting state over `n` environments (GRU state, previous action), as the Rust evaluation acts |
//! | [`run`] | a run directory's description and agent, loaded as `maple eval` loads them |
//! | [`dataset`] | `read_dataset` |
//! | [`train`] | `train`: request, run directory, the driver with the GIL released, progress and Ctrl-C |
//! | [`settings`] | `train`'s keywords as the library's `TrainSpec` |
//! | [`evaluate`] | `evaluate` |
//! | [`lab`] | `report`, `sweep_plan`, `sweep_cells`: run reports and sweeps as data |
//! | [`trace`] | evaluation environments that record each episode |
//! | [`arrays`] | NumPy arrays in and out |
//! | [`errors`] | `MapleError` and `ValueError`s |
//!
//! The extension module is `maple_rs._native`; `python/maple_rs/__init__.py` re-exports it and
//! points the MuJoCo model files at Gymnasium's when the repository's are not there. The
//! library `libmujoco.so.3.17.0` is found through the rpath `$ORIGIN/../mujoco` (the `mujoco`
//! wheel's copy, next to this package in `site-packages`), set by `build.rs`.

pub mod actor;
pub mod arrays;
pub mod dataset;
pub mod errors;
pub mod evaluate;
pub mod lab;
pub mod policy;
pub mod run;
pub mod settings;
pub mod trace;
pub mod train;

use pyo3::prelude::*;

/// Where the MuJoCo model XMLs are looked for now (`$MAPLE_MUJOCO_ASSETS`, else the
/// repository's `third_party/mujoco/assets` this module was built from).
#[pyfunction]
fn default_mujoco_assets() -> String {
    maple_env::mujoco::default_assets_dir().to_string_lossy().into_owned()
}

/// The compiled part of `maple_rs` (import `maple_rs`, which re-exports it).
#[pymodule]
#[pyo3(name = "_native")]
fn native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("MapleError", m.py().get_type::<errors::MapleError>())?;
    m.add_class::<policy::Policy>()?;
    m.add_function(wrap_pyfunction!(policy::load_policy, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::read_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(lab::report, m)?)?;
    m.add_function(wrap_pyfunction!(lab::sweep_plan, m)?)?;
    m.add_function(wrap_pyfunction!(lab::sweep_cells, m)?)?;
    m.add_function(wrap_pyfunction!(default_mujoco_assets, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
