//! NumPy arrays in and out: a `[rows, width]` float array (float32 or float64, any strides)
//! read into a row-major `Vec<f32>`, and row-major buffers returned as new arrays. Every
//! mismatch is a `ValueError` naming the argument and what was expected.

use numpy::{
    Element, PyArray1, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray2,
    PyUntypedArray, PyUntypedArrayMethods, dtype,
};
use pyo3::prelude::*;

use crate::errors::value_error;

/// The rows of `obj`, a 2-D float32/float64 array with `width` columns, as row-major f32
/// (float64 values rounded to the nearest f32, as the Rust environments do): `(data, rows)`.
pub fn rows_f32(obj: &Bound<'_, PyAny>, name: &str, width: usize) -> PyResult<(Vec<f32>, usize)> {
    let arr = obj.cast::<PyUntypedArray>().map_err(|_| {
        value_error(format!(
            "{name} must be a numpy array of shape [n, {width}], got {}",
            type_name(obj)
        ))
    })?;
    let shape = arr.shape();
    if shape.len() != 2 || shape[1] != width {
        return Err(value_error(format!(
            "{name} must have shape [n, {width}] (n environments, {width} values each), got {shape:?}"
        )));
    }
    let py = obj.py();
    let dt = arr.dtype();
    let data = if dt.is_equiv_to(&dtype::<f32>(py)) {
        let a: PyReadonlyArray2<'_, f32> = obj.extract()?;
        a.as_array().iter().copied().collect()
    } else if dt.is_equiv_to(&dtype::<f64>(py)) {
        let a: PyReadonlyArray2<'_, f64> = obj.extract()?;
        a.as_array().iter().map(|&x| x as f32).collect()
    } else {
        return Err(value_error(format!("{name} must be float32 or float64, got dtype {dt}")));
    };
    Ok((data, shape[0]))
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "an object".into())
}

/// A new `[rows, cols]` array holding the row-major `data`.
pub fn array2<'py, T: Element>(
    py: Python<'py>,
    data: Vec<T>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    if data.len() != rows * cols {
        return Err(value_error(format!(
            "internal: {} values do not fill [{rows}, {cols}]",
            data.len()
        )));
    }
    PyArray1::from_vec(py, data).reshape([rows, cols])
}

/// A new 1-D array holding `data`.
pub fn array1<'py, T: Element>(py: Python<'py>, data: &[T]) -> Bound<'py, PyArray1<T>> {
    PyArray1::from_slice(py, data)
}
