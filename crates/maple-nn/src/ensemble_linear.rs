//! `EnsembleLinear`: E independent fully connected layers applied in one batched operation,
//! member `e` mapping its own rows `x[e]` to `y[e]`. Members run in parallel (rayon) when the
//! work is large enough; each member's arithmetic is identical whatever the thread count, so
//! results are bitwise independent of it.

use crate::arena::{ParamArena, Slot, two_mut};
use crate::init::Init;
use crate::linear::Linear;
use crate::matmul::{Trans, matmul};
use maple_core::Rng;
use rayon::prelude::*;

/// E stacked linear layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EnsembleLinear {
    /// Number of members.
    pub members: usize,
    /// Input features per member.
    pub in_dim: usize,
    /// Output features per member.
    pub out_dim: usize,
    /// `[members, out, in]`.
    pub weight: Slot,
    /// `[members, out]`.
    pub bias: Slot,
}

/// Below this many multiply-adds a member's work is too small to be worth a thread.
const PAR_THRESHOLD: usize = 1 << 15;

impl EnsembleLinear {
    /// Allocates `name.weight` `[E, out, in]` and `name.bias` `[E, out]`.
    pub fn new(
        arena: &mut ParamArena,
        name: &str,
        members: usize,
        in_dim: usize,
        out_dim: usize,
    ) -> Self {
        let weight = arena.alloc(format!("{name}.weight"), &[members, out_dim, in_dim]);
        let bias = arena.alloc(format!("{name}.bias"), &[members, out_dim]);
        EnsembleLinear { members, in_dim, out_dim, weight, bias }
    }

    /// Initialises every member independently (member `e` uses `rng.fork(e)`), so a member's
    /// weights do not depend on how many members there are.
    pub fn init(&self, data: &mut [f32], init: Init, rng: &mut Rng) {
        let (w, b) = two_mut(data, self.weight, self.bias);
        for (e, (we, be)) in w
            .chunks_exact_mut(self.out_dim * self.in_dim)
            .zip(b.chunks_exact_mut(self.out_dim))
            .enumerate()
        {
            let mut r = rng.fork(e as u64);
            init.fill(we, be, self.in_dim, &mut r);
        }
        rng.next_u64();
    }

    /// Member `e` as a plain [`Linear`] whose slots point into this layer's tensors, for code
    /// that runs one member at a time (e.g. blocked inference over many rows).
    pub fn member(&self, e: usize) -> Linear {
        assert!(e < self.members, "member {e} of {}", self.members);
        Linear {
            in_dim: self.in_dim,
            out_dim: self.out_dim,
            weight: Slot { offset: self.weight.offset + e * self.wlen(), len: self.wlen() },
            bias: Slot { offset: self.bias.offset + e * self.out_dim, len: self.out_dim },
        }
    }

    fn wlen(&self) -> usize {
        self.out_dim * self.in_dim
    }

    /// `y[e, batch, out] = x[e, batch, in] · W[e]ᵀ + b[e]` for every member.
    pub fn forward(&self, p: &[f32], x: &[f32], batch: usize, y: &mut [f32]) {
        let (w, b) = (self.weight.of(p), self.bias.of(p));
        let (i, o) = (self.in_dim, self.out_dim);
        let y = &mut y[..self.members * batch * o];
        let job = |(e, ye): (usize, &mut [f32])| {
            let be = &b[e * o..(e + 1) * o];
            for row in ye.chunks_exact_mut(o) {
                row.copy_from_slice(be);
            }
            let xe = &x[e * batch * i..(e + 1) * batch * i];
            matmul(
                ye,
                xe,
                Trans::N,
                &w[e * self.wlen()..(e + 1) * self.wlen()],
                Trans::T,
                batch,
                i,
                o,
                true,
            );
        };
        if batch * i * o >= PAR_THRESHOLD {
            y.par_chunks_exact_mut(batch * o).enumerate().for_each(job);
        } else {
            y.chunks_exact_mut(batch * o).enumerate().for_each(job);
        }
    }

    /// Like [`EnsembleLinear::forward`], with every member reading the same rows `x[batch, in]`.
    pub fn forward_shared_input(&self, p: &[f32], x: &[f32], batch: usize, y: &mut [f32]) {
        let (w, b) = (self.weight.of(p), self.bias.of(p));
        let (i, o) = (self.in_dim, self.out_dim);
        let y = &mut y[..self.members * batch * o];
        let job = |(e, ye): (usize, &mut [f32])| {
            let be = &b[e * o..(e + 1) * o];
            for row in ye.chunks_exact_mut(o) {
                row.copy_from_slice(be);
            }
            matmul(
                ye,
                &x[..batch * i],
                Trans::N,
                &w[e * self.wlen()..(e + 1) * self.wlen()],
                Trans::T,
                batch,
                i,
                o,
                true,
            );
        };
        if batch * i * o >= PAR_THRESHOLD {
            y.par_chunks_exact_mut(batch * o).enumerate().for_each(job);
        } else {
            y.chunks_exact_mut(batch * o).enumerate().for_each(job);
        }
    }

    /// Accumulates every member's weight and bias gradients into `g` and, when asked, writes
    /// `dx[e] = dy[e] · W[e]`.
    pub fn backward(
        &self,
        p: &[f32],
        g: &mut [f32],
        x: &[f32],
        dy: &[f32],
        batch: usize,
        dx: Option<&mut [f32]>,
    ) {
        let (i, o) = (self.in_dim, self.out_dim);
        let w = self.weight.of(p);
        let (gw, gb) = two_mut(g, self.weight, self.bias);
        let wl = self.wlen();
        let job = |(e, (gwe, gbe)): (usize, (&mut [f32], &mut [f32]))| {
            let dye = &dy[e * batch * o..(e + 1) * batch * o];
            let xe = &x[e * batch * i..(e + 1) * batch * i];
            matmul(gwe, dye, Trans::T, xe, Trans::N, o, batch, i, true);
            for row in dye.chunks_exact(o) {
                gbe.iter_mut().zip(row).for_each(|(b, &d)| *b += d);
            }
        };
        let par = batch * i * o >= PAR_THRESHOLD;
        if par {
            gw.par_chunks_exact_mut(wl).zip(gb.par_chunks_exact_mut(o)).enumerate().for_each(job);
        } else {
            gw.chunks_exact_mut(wl).zip(gb.chunks_exact_mut(o)).enumerate().for_each(job);
        }
        if let Some(dx) = dx {
            let job = |(e, dxe): (usize, &mut [f32])| {
                let dye = &dy[e * batch * o..(e + 1) * batch * o];
                matmul(dxe, dye, Trans::N, &w[e * wl..(e + 1) * wl], Trans::N, batch, o, i, false);
            };
            let dx = &mut dx[..self.members * batch * i];
            if par {
                dx.par_chunks_exact_mut(batch * i).enumerate().for_each(job);
            } else {
                dx.chunks_exact_mut(batch * i).enumerate().for_each(job);
            }
        }
    }
}
