//! Observation normalisation of the offline baselines (TD3+BC, CORL's IQL preset): per-dimension
//! mean `μ` and standard deviation `σ` of the dataset's observations, applied as `(s − μ)/σ` to
//! `s`, `s′` and every observation the policy acts on (baselines.md §2: TD3BC
//! `utils.py::normalize_states`, `eval_policy`; CORL `compute_mean_std`).

/// Per-dimension `μ` and `σ` of a dataset's observations; [`ObsNormalizer::apply`] maps `s` to
/// `(s − μ)/σ`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObsNormalizer {
    /// `μ [S]`.
    pub mean: Vec<f32>,
    /// `σ [S]` (already including the `eps` of [`ObsNormalizer::from_observations`]).
    pub std: Vec<f32>,
}

impl ObsNormalizer {
    /// `μ` and the population standard deviation (divisor `N`, numpy's `std`) of every column
    /// of `obs[N, dim]`, accumulated in `f64` (two passes), then `σ = std + eps` (TD3+BC and
    /// CORL use `eps = 1e-3`). With no rows it is [`ObsNormalizer::identity`].
    ///
    /// # Panics
    /// If `dim` is 0 or `obs.len()` is not a multiple of `dim`.
    pub fn from_observations(obs: &[f32], dim: usize, eps: f32) -> Self {
        assert!(dim > 0 && obs.len().is_multiple_of(dim), "obs of {} values, dim {dim}", obs.len());
        let n = obs.len() / dim;
        if n == 0 {
            return Self::identity(dim);
        }
        let mut sum = vec![0.0f64; dim];
        for row in obs.chunks_exact(dim) {
            sum.iter_mut().zip(row).for_each(|(s, &x)| *s += x as f64);
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        let mut sq = vec![0.0f64; dim];
        for row in obs.chunks_exact(dim) {
            for ((q, &x), m) in sq.iter_mut().zip(row).zip(&mean) {
                let d = x as f64 - m;
                *q += d * d;
            }
        }
        ObsNormalizer {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: sq.iter().map(|q| ((q / n as f64).sqrt() + eps as f64) as f32).collect(),
        }
    }

    /// `μ = 0`, `σ = 1`: observations pass unchanged.
    pub fn identity(dim: usize) -> Self {
        ObsNormalizer { mean: vec![0.0; dim], std: vec![1.0; dim] }
    }

    /// Observation dimension `S`.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// `out = (obs − μ)/σ` row by row, for `obs[n, S]` and `out` of the same length.
    pub fn apply(&self, obs: &[f32], out: &mut [f32]) {
        let s = self.dim();
        assert_eq!(obs.len(), out.len(), "ObsNormalizer::apply: lengths differ");
        for (o, x) in out.chunks_exact_mut(s).zip(obs.chunks_exact(s)) {
            for j in 0..s {
                o[j] = (x[j] - self.mean[j]) / self.std[j];
            }
        }
    }

    /// Why these statistics cannot normalise `dim`-dimensional observations (lengths differ, a
    /// `μ` that is not finite, or a `σ` that is not positive and finite), if they cannot.
    pub fn check(&self, dim: usize) -> Result<(), String> {
        if self.mean.len() != dim || self.std.len() != dim {
            return Err(format!(
                "mean has {} and std {} entries, observations {dim}",
                self.mean.len(),
                self.std.len()
            ));
        }
        if let Some(j) = self.mean.iter().position(|m| !m.is_finite()) {
            return Err(format!("mean[{j}] = {} is not finite", self.mean[j]));
        }
        if let Some(j) = self.std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(format!("std[{j}] = {} must be positive and finite", self.std[j]));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
