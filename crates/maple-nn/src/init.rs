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
            Init::Constant { value } => {
                weight.fill(value);
                bias.fill(value);
            }
        }
    }
}
