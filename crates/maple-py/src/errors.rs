//! How Rust errors reach Python: a failure of the library (a dataset it cannot read, a run
//! directory that is not one, a training run that fails) is a [`MapleError`]; a bad argument
//! (a shape, a dtype, an unknown name or setting) is a `ValueError`. Nothing panics on bad
//! input.
//!
//! `MapleError` derives from `Exception` only, not from `OSError`: the library's errors mix
//! I/O (a missing file) with content (a malformed dataset, a diverged run), and one class with
//! the library's own message is easier to catch than a split that would follow Rust's enums.

use pyo3::PyErr;
use pyo3::exceptions::{PyException, PyValueError};

pyo3::create_exception!(
    maple_rs,
    MapleError,
    PyException,
    "A maple-rs library error: the message is the one the `maple` command line prints (the \
     error, then one `caused by:` line per cause)."
);

/// `e` and its causes as `maple` prints them (without the `error: ` prefix): the error, then
/// `\n  caused by: <cause>` for every source that adds information (a cause whose text is
/// already part of what was said is left out, so each fact appears once).
pub fn chain_message(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut said = vec![text.clone()];
    let mut cause = e.source();
    while let Some(c) = cause {
        let line = c.to_string();
        if !said.iter().any(|s| s.contains(line.trim())) {
            text.push_str("\n  caused by: ");
            text.push_str(&line);
            said.push(line);
        }
        cause = c.source();
    }
    text
}

/// A [`MapleError`] carrying `e`'s message chain.
pub fn maple_error(e: &(dyn std::error::Error + 'static)) -> PyErr {
    MapleError::new_err(chain_message(e))
}

/// A `ValueError` with `msg`.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}
