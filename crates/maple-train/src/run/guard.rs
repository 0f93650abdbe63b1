//! The divergence guard: an epoch's update means and the agent's parameters must be finite,
//! and the Q-values within a bound.

use maple_nn::Checkpoint;

use crate::error::RunError;
use crate::run::metrics::UpdateMeans;

/// The divergence guard on one epoch's update means: every reported metric finite, and
/// `|train/q1_mean|` and `|train/target_q_mean|` at most `q_abs_limit`.
pub fn check_updates(epoch: usize, m: &UpdateMeans, q_abs_limit: f64) -> Result<(), RunError> {
    for (name, v) in m.named() {
        if !v.is_finite() {
            return Err(RunError::Diverged {
                epoch,
                metric: name.into(),
                value: v,
                why: "not finite".into(),
            });
        }
        let is_q = name == "train/q1_mean" || name == "train/target_q_mean";
        if is_q && v.abs() > q_abs_limit {
            return Err(RunError::Diverged {
                epoch,
                metric: name.into(),
                value: v,
                why: format!("|Q| beyond q_abs_limit = {q_abs_limit:e}"),
            });
        }
    }
    Ok(())
}

/// The first non-finite parameter tensor of `ck`, if any.
pub fn non_finite_tensor(ck: &Checkpoint) -> Option<&str> {
    ck.tensors.iter().find(|(_, (_, v))| v.iter().any(|x| !x.is_finite())).map(|(k, _)| k.as_str())
}

#[cfg(test)]
mod tests;
