//! Weight initialisation schemes, each named after the library whose default it reproduces.
//! All draws come from an explicit [`Rng`].

use maple_core::Rng;

/// How to fill a weight matrix of shape `[fan_out, fan_in]` and its bias.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Init {
    /// PyTorch's `nn.Linear` default: weight `kaiming_uniform_(a=√5)`, which is
    /// `U(−1/√fan_in, 1/√fan_in)`, and bias `U(−1/√fan_in, 1/√fan_in)`.
    TorchLinear,
    /// PyTorch's `nn.GRU` default: every weight and bias `U(−1/√hidden, 1/√hidden)`; `bound` is
    /// `1/√hidden`.
    Uniform {
        /// Half-width of the interval, used for weights and biases alike.
        bound: f32,
    },
    /// TensorFlow's truncated normal (±2σ) with `σ = 1/(2√fan_in)`, zero bias: the official
    /// MAPLE/MOPO dynamics-ensemble initialiser.
    TruncatedNormalFanIn,
    /// Glorot/Xavier uniform `U(±√(6/(fan_in+fan_out)))`, zero bias: TensorFlow's dense default.
    XavierUniform,
    /// A random (semi-)orthogonal weight times `gain`, zero bias: JAX/Flax's
    /// `nn.initializers.orthogonal(gain)` as IQL's reference code uses it (gain √2). The rows
    /// (when `fan_out ≤ fan_in`) or the columns are orthonormal before the gain: the
    /// Gram–Schmidt orthonormalisation of a standard normal matrix, which is the Q of its QR
    /// decomposition with a positive diagonal R (the sign correction of Saxe et al. 2014).
    Orthogonal {
        /// The scale of the orthonormal matrix.
        gain: f32,
    },
    /// Every weight and bias equal to a constant.
    Constant {
        /// The value.
        value: f32,
    },
}

impl Init {
    /// Fills `weight` (`fan_out · fan_in` values) and `bias` (`fan_out` values, may be empty).
    pub fn fill(self, weight: &mut [f32], bias: &mut [f32], fan_in: usize, rng: &mut Rng) {
        let fan_out = weight.len() / fan_in.max(1);
        match self {
            Init::TorchLinear => {
                let bound = 1.0 / (fan_in as f32).sqrt();
                weight.iter_mut().for_each(|w| *w = rng.uniform_range(-bound, bound));
                bias.iter_mut().for_each(|b| *b = rng.uniform_range(-bound, bound));
            }
            Init::Uniform { bound } => {
                weight.iter_mut().for_each(|w| *w = rng.uniform_range(-bound, bound));
                bias.iter_mut().for_each(|b| *b = rng.uniform_range(-bound, bound));
            }
            Init::TruncatedNormalFanIn => {
                let std = 1.0 / (2.0 * (fan_in as f32).sqrt());
                weight.iter_mut().for_each(|w| *w = rng.truncated_normal(std));
                bias.fill(0.0);
            }
            Init::XavierUniform => {
                let bound = (6.0 / (fan_in + fan_out) as f32).sqrt();
                weight.iter_mut().for_each(|w| *w = rng.uniform_range(-bound, bound));
                bias.fill(0.0);
            }
            Init::Orthogonal { gain } => {
                orthogonal(weight, fan_out, fan_in, gain, rng);
                bias.fill(0.0);
            }
            Init::Constant { value } => {
                weight.fill(value);
                bias.fill(value);
            }
        }
    }
}

/// Fills the row-major `rows × cols` `weight` with `gain` times a random matrix whose rows
/// (`rows ≤ cols`) or columns (`rows > cols`) are orthonormal: `k = min(rows, cols)` standard
/// normal vectors of length `n = max(rows, cols)`, drawn in order, orthonormalised by modified
/// Gram–Schmidt in `f64` (twice, for accuracy), are the rows or the columns.
fn orthogonal(weight: &mut [f32], rows: usize, cols: usize, gain: f32, rng: &mut Rng) {
    let (n, k) = (rows.max(cols), rows.min(cols));
    let mut q: Vec<Vec<f64>> =
        (0..k).map(|_| (0..n).map(|_| rng.normal() as f64).collect()).collect();
    for j in 0..k {
        for _ in 0..2 {
            let (done, rest) = q.split_at_mut(j);
            let v = &mut rest[0];
            for u in done.iter() {
                let d: f64 = u.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(u).for_each(|(x, &y)| *x -= d * y);
            }
        }
        let norm = q[j].iter().map(|x| x * x).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
        q[j].iter_mut().for_each(|x| *x /= norm);
    }
    for r in 0..rows {
        for c in 0..cols {
            let x = if rows <= cols { q[r][c] } else { q[c][r] };
            weight[r * cols + c] = (gain as f64 * x) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `gain⁻²·W Wᵀ` (wide or square) or `gain⁻²·Wᵀ W` (tall) is the identity, the bias is
    /// zero, the same seed gives the same matrix, another seed another one.
    #[test]
    fn orthogonal_weights_have_orthonormal_rows_or_columns() {
        for (rows, cols) in [(1, 1), (3, 3), (4, 9), (9, 4), (256, 17), (1, 256)] {
            let gain = std::f32::consts::SQRT_2;
            let mut w = vec![0.0f32; rows * cols];
            let mut b = vec![1.0f32; rows];
            Init::Orthogonal { gain }.fill(&mut w, &mut b, cols, &mut Rng::new(3));
            assert!(b.iter().all(|&x| x == 0.0));
            let (outer, inner) = (rows.min(cols), rows.max(cols));
            let at = |i: usize, t: usize| -> f64 {
                let (r, c) = if rows <= cols { (i, t) } else { (t, i) };
                w[r * cols + c] as f64 / gain as f64
            };
            for i in 0..outer {
                for j in 0..outer {
                    let dot: f64 = (0..inner).map(|t| at(i, t) * at(j, t)).sum();
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-5, "{rows}×{cols} ({i}, {j}): {dot}");
                }
            }
            let mut again = vec![0.0f32; rows * cols];
            Init::Orthogonal { gain }.fill(&mut again, &mut b, cols, &mut Rng::new(3));
            assert_eq!(w, again);
            Init::Orthogonal { gain }.fill(&mut again, &mut b, cols, &mut Rng::new(4));
            assert!(rows * cols == 1 || w != again, "{rows}×{cols}: another seed, the same matrix");
        }
        // 1×1: ±gain.
        let mut w = [0.0f32];
        Init::Orthogonal { gain: 2.0 }.fill(&mut w, &mut [], 1, &mut Rng::new(0));
        assert_eq!(w[0].abs(), 2.0);
    }
}
