//! Summary statistics of a sample, defined once for every report: the mean, the population
//! standard deviation (the spread of the values themselves: evaluation returns, seeds of a
//! table cell as in D4RL-style tables) and the standard error of the mean (sample standard
//! deviation over `√n`: the whiskers of the sweep figures and the Treasure tables).
//!
//! Sums run in slice order, so a result is the same bits for the same values.
//!
//! ```
//! use maple_core::stats;
//! let v = [1.0, 2.0, 3.0, 4.0];
//! assert_eq!(stats::mean(&v), 2.5);
//! assert_eq!(stats::mean_std(&v), (2.5, 1.25f64.sqrt()));
//! assert_eq!(stats::standard_error(&v), Some((5.0f64 / 3.0 / 4.0).sqrt()));
//! ```

/// The mean; NaN for an empty sample.
pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// `Σ (x − m)²` over the sample.
fn squared_deviations(v: &[f64], m: f64) -> f64 {
    v.iter().map(|x| (x - m) * (x - m)).sum::<f64>()
}

/// The mean and the population standard deviation `√(Σ (x − m)² / n)`; `(NaN, NaN)` for an
/// empty sample, `(x, 0)` for one value.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = mean(v);
    (m, (squared_deviations(v, m) / v.len() as f64).sqrt())
}

/// The standard error of the mean, `s / √n` with the sample standard deviation
/// `s = √(Σ (x − m)² / (n − 1))`; `None` below two values.
pub fn standard_error(v: &[f64]) -> Option<f64> {
    let n = v.len();
    if n < 2 {
        return None;
    }
    let var = squared_deviations(v, mean(v)) / (n - 1) as f64;
    Some((var / n as f64).sqrt())
}

/// The mean and its standard error, the error 0 below two values (NaN mean when empty).
pub fn mean_se(v: &[f64]) -> (f64, f64) {
    (mean(v), standard_error(v).unwrap_or(0.0))
}

#[cfg(test)]
mod tests;
