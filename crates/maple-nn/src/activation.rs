//! Element-wise activations with explicit forward and backward.
//!
//! `forward` maps pre-activations `x` to outputs `y`; `backward` turns `dy` into `dx` given both
//! (each activation uses whichever is cheaper: relu/tanh/sigmoid read `y`, swish reads `x`).

use crate::fastmath;

/// The activations MAPLE's networks use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `y = x`.
    Identity,
    /// `y = max(x, 0)`; the derivative at 0 is taken as 0 (PyTorch's convention).
    Relu,
    /// `y = tanh(x)`.
    Tanh,
    /// `y = 1 / (1 + e^{-x})`.
    Sigmoid,
    /// `y = x · sigmoid(x)` (also called SiLU), used by the dynamics ensemble.
    Swish,
}

/// The logistic function (branch-free, vectorisable; see [`crate::fastmath`]).
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    fastmath::sigmoid(x)
}

/// `ln(1 + e^x)` without overflow.
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else if x < -20.0 {
        x.exp()
    } else {
        x.exp().ln_1p()
    }
}

impl Activation {
    /// Applies the activation: `y[i] = f(x[i])`.
    pub fn forward(self, x: &[f32], y: &mut [f32]) {
        debug_assert_eq!(x.len(), y.len());
        match self {
            Activation::Identity => y.copy_from_slice(x),
            Activation::Relu => y.iter_mut().zip(x).for_each(|(y, &x)| *y = x.max(0.0)),
            Activation::Tanh => y.iter_mut().zip(x).for_each(|(y, &x)| *y = fastmath::tanh(x)),
            Activation::Sigmoid => y.iter_mut().zip(x).for_each(|(y, &x)| *y = sigmoid(x)),
            Activation::Swish => y.iter_mut().zip(x).for_each(|(y, &x)| *y = x * sigmoid(x)),
        }
    }

    /// Applies the activation in place.
    pub fn forward_inplace(self, xy: &mut [f32]) {
        match self {
            Activation::Identity => {}
            Activation::Relu => xy.iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Tanh => xy.iter_mut().for_each(|v| *v = fastmath::tanh(*v)),
            Activation::Sigmoid => xy.iter_mut().for_each(|v| *v = sigmoid(*v)),
            Activation::Swish => xy.iter_mut().for_each(|v| *v *= sigmoid(*v)),
        }
    }

    /// Whether [`Activation::backward`] needs the pre-activation `x` (otherwise `y` suffices and
    /// callers may run the activation in place).
    pub fn needs_input(self) -> bool {
        matches!(self, Activation::Swish)
    }

    /// `dx[i] = f'(x[i]) · dy[i]`. `x` may be empty when [`Activation::needs_input`] is false.
    pub fn backward(self, x: &[f32], y: &[f32], dy: &[f32], dx: &mut [f32]) {
        debug_assert_eq!(y.len(), dy.len());
        debug_assert_eq!(dx.len(), dy.len());
        match self {
            Activation::Identity => dx.copy_from_slice(dy),
            Activation::Relu => {
                for ((d, &y), &g) in dx.iter_mut().zip(y).zip(dy) {
                    *d = if y > 0.0 { g } else { 0.0 };
                }
            }
            Activation::Tanh => {
                for ((d, &y), &g) in dx.iter_mut().zip(y).zip(dy) {
                    *d = g * (1.0 - y * y);
                }
            }
            Activation::Sigmoid => {
                for ((d, &y), &g) in dx.iter_mut().zip(y).zip(dy) {
                    *d = g * y * (1.0 - y);
                }
            }
            Activation::Swish => {
                for ((d, &x), &g) in dx.iter_mut().zip(x).zip(dy) {
                    let s = sigmoid(x);
                    *d = g * s * (1.0 + x * (1.0 - s));
                }
            }
        }
    }

    /// In-place backward: `g[i] ← f'(·) · g[i]`, for activations that need only `y`.
    pub fn backward_inplace(self, y: &[f32], g: &mut [f32]) {
        debug_assert!(!self.needs_input());
        match self {
            Activation::Identity => {}
            Activation::Relu => g.iter_mut().zip(y).for_each(|(g, &y)| {
                if y <= 0.0 {
                    *g = 0.0
                }
            }),
            Activation::Tanh => g.iter_mut().zip(y).for_each(|(g, &y)| *g *= 1.0 - y * y),
            Activation::Sigmoid => g.iter_mut().zip(y).for_each(|(g, &y)| *g *= y * (1.0 - y)),
            Activation::Swish => unreachable!("swish needs its input"),
        }
    }
}
