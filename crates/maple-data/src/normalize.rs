//! Per-dimension standardisation (mean / std), serialisable so it can travel with a model.

use serde::{Deserialize, Serialize};

/// A normaliser could not be fitted or applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NormalizerError {
    /// No rows to fit on, or a zero width.
    #[error("cannot fit a normaliser on {rows} rows of width {dim}")]
    Empty {
        /// Rows given.
        rows: usize,
        /// Width given.
        dim: usize,
    },
    /// The data length is not a multiple of the normaliser's width.
    #[error("data of length {len} is not a whole number of rows of width {dim}")]
    Width {
        /// Data length.
        len: usize,
        /// Expected row width.
        dim: usize,
    },
}

/// `x' = (x - mean) / std`, per dimension. A dimension whose std is below `1e-12` (constant in
/// the data) gets std 1, so it is centred but not blown up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// `[D]`
    pub mean: Vec<f32>,
    /// `[D]`, all > 0.
    pub std: Vec<f32>,
}

/// The std floor below which a dimension is treated as constant.
pub const MIN_STD: f64 = 1e-12;

impl Normalizer {
    /// Fits on `data` `[rows, dim]` row-major; statistics accumulate in f64 (population std,
    /// as NumPy's default `ddof = 0`).
    pub fn fit(data: &[f32], dim: usize) -> Result<Self, NormalizerError> {
        if dim == 0 || data.is_empty() {
            return Err(NormalizerError::Empty { rows: data.len() / dim.max(1), dim });
        }
        if !data.len().is_multiple_of(dim) {
            return Err(NormalizerError::Width { len: data.len(), dim });
        }
        let rows = (data.len() / dim) as f64;
        let mut mean = vec![0.0f64; dim];
        for row in data.chunks_exact(dim) {
            for (m, &x) in mean.iter_mut().zip(row) {
                *m += x as f64;
            }
        }
        for m in &mut mean {
            *m /= rows;
        }
        let mut var = vec![0.0f64; dim];
        for row in data.chunks_exact(dim) {
            for ((v, &x), m) in var.iter_mut().zip(row).zip(&mean) {
                let d = x as f64 - m;
                *v += d * d;
            }
        }
        let std = var
            .iter()
            .map(|v| {
                let s = (v / rows).sqrt();
                if s < MIN_STD || !s.is_finite() { 1.0 } else { s as f32 }
            })
            .collect();
        Ok(Normalizer { mean: mean.into_iter().map(|m| m as f32).collect(), std })
    }

    /// The identity normaliser of width `dim`.
    pub fn identity(dim: usize) -> Self {
        Normalizer { mean: vec![0.0; dim], std: vec![1.0; dim] }
    }

    /// Width D.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    fn check(&self, data: &[f32]) -> Result<(), NormalizerError> {
        if self.dim() == 0 || !data.len().is_multiple_of(self.dim()) {
            return Err(NormalizerError::Width { len: data.len(), dim: self.dim() });
        }
        Ok(())
    }

    /// Normalises `data` `[rows, D]` in place.
    pub fn transform(&self, data: &mut [f32]) -> Result<(), NormalizerError> {
        self.check(data)?;
        for row in data.chunks_exact_mut(self.dim()) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = (*x - m) / s;
            }
        }
        Ok(())
    }

    /// Undoes [`Normalizer::transform`] in place.
    pub fn inverse(&self, data: &mut [f32]) -> Result<(), NormalizerError> {
        self.check(data)?;
        for row in data.chunks_exact_mut(self.dim()) {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = *x * s + m;
            }
        }
        Ok(())
    }
}
