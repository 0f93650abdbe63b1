//! `maple_rs.read_dataset`: a D4RL HDF5 file, a Minari dataset folder or an `.npz` archive
//! read by `maple_data::read_dataset` (what `maple train` and `maple inspect` read) into NumPy
//! arrays.

use std::path::PathBuf;

use maple_data::{ReadOptions, read_dataset as read};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{array1, array2};
use crate::errors::maple_error;

/// Reads the dataset at `path` (D4RL HDF5, Minari folder or `.npz` with D4RL key names) with
/// the library's default options (timeouts synthesised at 1000 steps for files without them,
/// non-finite values refused).
///
/// Returns a dict of arrays: `observations` `[N, S]` float32, `actions` `[N, A]` float32,
/// `rewards` `[N]` float32, `terminals` `[N]` bool, `timeouts` `[N]` bool, and
/// `next_observations` `[N, S]` float32 when the file has them. Errors: `MapleError` with the
/// message `maple inspect` prints (missing file, unknown format, a malformed key).
#[pyfunction]
pub fn read_dataset(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    let ds = py.detach(|| read(&path, &ReadOptions::default())).map_err(|e| maple_error(&e))?;
    let (n, s, a) = (ds.len(), ds.obs_dim(), ds.act_dim());
    let out = PyDict::new(py);
    out.set_item("observations", array2(py, ds.observations().to_vec(), n, s)?)?;
    out.set_item("actions", array2(py, ds.actions().to_vec(), n, a)?)?;
    out.set_item("rewards", array1(py, ds.rewards()))?;
    out.set_item("terminals", array1(py, ds.terminals()))?;
    out.set_item("timeouts", array1(py, ds.timeouts()))?;
    if let Some(next) = ds.next_observations() {
        out.set_item("next_observations", array2(py, next.to_vec(), n, s)?)?;
    }
    Ok(out)
}
