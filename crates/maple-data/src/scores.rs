//! D4RL normalised scores (`docs/REFERENCES.md` R4.2).

/// The locomotion task: one type for the whole workspace, defined in `maple-env` (whose
/// MuJoCo part is a feature this crate does not use). [`Task::from_dataset_name`] recognises
/// it in a dataset name, [`Task::d4rl_ref_scores`] gives D4RL's reference returns.
pub use maple_env::Task;

/// `100 * (ret - min) / (max - min)`, D4RL's normalised score (×100).
pub fn normalized_score(ret: f64, ref_min: f64, ref_max: f64) -> f64 {
    100.0 * (ret - ref_min) / (ref_max - ref_min)
}

#[cfg(test)]
mod tests;
