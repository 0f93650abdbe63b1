//! `Linear`: `y = x · Wᵀ + b` with `W` stored `[out, in]` (PyTorch's layout, so checkpoints map
//! one-to-one onto a PyTorch `state_dict`).

use crate::arena::{ParamArena, Slot, two_mut};
use crate::init::Init;
use crate::matmul::{Trans, matmul};
use maple_core::Rng;

/// A fully connected layer. Holds only where its parameters live.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Linear {
    /// Input features.
    pub in_dim: usize,
    /// Output features.
    pub out_dim: usize,
    /// `[out, in]`.
    pub weight: Slot,
    /// `[out]`.
    pub bias: Slot,
}

impl Linear {
    /// Allocates `name.weight` and `name.bias` in `arena` (zero-filled; call [`Linear::init`]).
    pub fn new(arena: &mut ParamArena, name: &str, in_dim: usize, out_dim: usize) -> Self {
        let weight = arena.alloc(format!("{name}.weight"), &[out_dim, in_dim]);
        let bias = arena.alloc(format!("{name}.bias"), &[out_dim]);
        Linear { in_dim, out_dim, weight, bias }
    }

    /// Initialises the weights in `data` (an arena's values) with `init`.
    pub fn init(&self, data: &mut [f32], init: Init, rng: &mut Rng) {
        let (w, b) = two_mut(data, self.weight, self.bias);
        init.fill(w, b, self.in_dim, rng);
    }

    /// `y[batch, out] = x[batch, in] · Wᵀ + b`.
    pub fn forward(&self, p: &[f32], x: &[f32], batch: usize, y: &mut [f32]) {
        let y = &mut y[..batch * self.out_dim];
        let b = self.bias.of(p);
        for row in y.chunks_exact_mut(self.out_dim) {
            row.copy_from_slice(b);
        }
        matmul(y, x, Trans::N, self.weight.of(p), Trans::T, batch, self.in_dim, self.out_dim, true);
    }

    /// Writes only the input gradient `dx = dy · W` (no parameter gradients), e.g. to push an
    /// actor's gradient through a critic whose own parameters are not being updated.
    pub fn backward_input(&self, p: &[f32], dy: &[f32], batch: usize, dx: &mut [f32]) {
        matmul(
            dx,
            dy,
            Trans::N,
            self.weight.of(p),
            Trans::N,
            batch,
            self.out_dim,
            self.in_dim,
            false,
        );
    }

    /// Accumulates `dW += dyᵀ·x` and `db += Σ_rows dy` into `g`, and writes (overwrites)
    /// `dx = dy · W` when asked.
    pub fn backward(
        &self,
        p: &[f32],
        g: &mut [f32],
        x: &[f32],
        dy: &[f32],
        batch: usize,
        dx: Option<&mut [f32]>,
    ) {
        let (gw, gb) = two_mut(g, self.weight, self.bias);
        matmul(gw, dy, Trans::T, x, Trans::N, self.out_dim, batch, self.in_dim, true);
        for row in dy[..batch * self.out_dim].chunks_exact(self.out_dim) {
            gb.iter_mut().zip(row).for_each(|(b, &d)| *b += d);
        }
        if let Some(dx) = dx {
            matmul(
                dx,
                dy,
                Trans::N,
                self.weight.of(p),
                Trans::N,
                batch,
                self.out_dim,
                self.in_dim,
                false,
            );
        }
    }
}
