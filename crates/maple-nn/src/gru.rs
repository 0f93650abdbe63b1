//! `Gru`: a single-layer gated recurrent unit in the PyTorch/cuDNN formulation
//!
//! ```text
//! r_t = σ(W_ir x_t + b_ir + W_hr h_{t−1} + b_hr)
//! z_t = σ(W_iz x_t + b_iz + W_hz h_{t−1} + b_hz)
//! n_t = tanh(W_in x_t + b_in + r_t ⊙ (W_hn h_{t−1} + b_hn))
//! h_t = (1 − z_t) ⊙ n_t + z_t ⊙ h_{t−1}
//! ```
//!
//! with `W_ih = [W_ir; W_iz; W_in]` stored `[3H, in]` and `W_hh` `[3H, H]` (PyTorch's
//! `weight_ih_l0` / `weight_hh_l0` layout and gate order r, z, n).
//!
//! Sequences are batch-major (`x[B, T, in]`, like `batch_first=True`) with a per-step validity
//! mask `m[B, T]`: where `m = 0` the hidden state is carried over unchanged
//! (`h_t = h_{t−1}`), which is how rows of different lengths share one batch. The input
//! projection for all steps is one matrix product; each step adds one `[B,H]·[H,3H]` product.
//! Backward is full BPTT over the window, optionally from a given initial state (whose gradient
//! is returned) and with a gradient on the final state.

use crate::activation::sigmoid;
use crate::arena::{ParamArena, Slot, two_mut};
use crate::init::Init;
use crate::matmul::{Trans, matmul};
use maple_core::Rng;

/// A GRU layer definition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Gru {
    /// Input features.
    pub in_dim: usize,
    /// Hidden units `H`.
    pub hidden: usize,
    /// `[3H, in]`.
    pub w_ih: Slot,
    /// `[3H, H]`.
    pub w_hh: Slot,
    /// `[3H]`.
    pub b_ih: Slot,
    /// `[3H]`.
    pub b_hh: Slot,
}

/// What [`Gru::forward`] keeps for [`Gru::backward`], sized for `max_batch × max_steps`.
#[derive(Clone, Debug)]
pub struct GruCache {
    max_batch: usize,
    max_steps: usize,
    batch: usize,
    steps: usize,
    /// `[B·T, 3H]`: input projections (+ b_ih), later reused for their gradients.
    gi: Vec<f32>,
    /// `[T+1, B, H]`: hidden states, time-major; `hs[0] = h0`.
    hs: Vec<f32>,
    /// `[T, B, H]` each: gates and `W_hn h + b_hn`.
    r: Vec<f32>,
    z: Vec<f32>,
    n: Vec<f32>,
    ghn: Vec<f32>,
    /// `[B, 3H]` scratch for the recurrent projection of one step.
    gh: Vec<f32>,
    /// `[T, B, 3H]`: gradients of the recurrent pre-activations.
    dgh: Vec<f32>,
    /// `[B, H]` scratch for the running hidden-state gradient.
    dh: Vec<f32>,
    dh_next: Vec<f32>,
    /// `[B, T]` copy of the mask.
    mask: Vec<f32>,
}

impl GruCache {
    /// Rows of the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }
    /// Steps of the last forward pass.
    pub fn steps(&self) -> usize {
        self.steps
    }
    /// The hidden state after the last step of the last forward pass, `[B, H]`.
    pub fn final_hidden(&self) -> &[f32] {
        let bh = self.batch * self.hidden();
        &self.hs[self.steps * bh..(self.steps + 1) * bh]
    }
    fn hidden(&self) -> usize {
        self.dh.len() / self.max_batch.max(1)
    }
}

/// Gate loops over at least this many `(row, unit)` elements split their rows in two parallel
/// halves (below it the task hand-off costs more than it saves).
const GATE_PAR_MIN_ELEMS: usize = 16 * 1024;

/// Copies `bias` into every row of `rows` (`[n, bias.len()]`): the bias term a projection
/// accumulates onto.
#[inline]
fn fill_rows(rows: &mut [f32], bias: &[f32]) {
    for row in rows.chunks_exact_mut(bias.len()) {
        row.copy_from_slice(bias);
    }
}

/// Adds every row of `rows` (`[n, acc.len()]`) into `acc`, in row order: a bias gradient.
#[inline]
fn add_rows(acc: &mut [f32], rows: &[f32]) {
    for row in rows.chunks_exact(acc.len()) {
        acc.iter_mut().zip(row).for_each(|(b, &d)| *b += d);
    }
}

/// The forward pass's values for some rows at one step, read by the gate backward loop: `mask`,
/// `dy` batch-major from the first row (`[rows, T]`, `[rows, T, H]`), the rest `[rows, H]`.
struct GateRows<'a> {
    mask: &'a [f32],
    dy: &'a [f32],
    r: &'a [f32],
    z: &'a [f32],
    n: &'a [f32],
    ghn: &'a [f32],
    hprev: &'a [f32],
    dh: &'a [f32],
}

impl<'a> GateRows<'a> {
    /// The first `k` rows and the rest.
    fn split_at(&self, k: usize, steps: usize, h: usize) -> (GateRows<'a>, GateRows<'a>) {
        let two = |x: &'a [f32], w: usize| x.split_at(k * w);
        let (m0, m1) = two(self.mask, steps);
        let (y0, y1) = two(self.dy, steps * h);
        let (r0, r1) = two(self.r, h);
        let (z0, z1) = two(self.z, h);
        let (n0, n1) = two(self.n, h);
        let (g0, g1) = two(self.ghn, h);
        let (p0, p1) = two(self.hprev, h);
        let (d0, d1) = two(self.dh, h);
        (
            GateRows { mask: m0, dy: y0, r: r0, z: z0, n: n0, ghn: g0, hprev: p0, dh: d0 },
            GateRows { mask: m1, dy: y1, r: r1, z: z1, n: n1, ghn: g1, hprev: p1, dh: d1 },
        )
    }

    /// Step `t`'s gate gradients for these rows: `dgi` (rows of `[rows, T, 3H]`), `dgh_t`
    /// (`[rows, 3H]`) and the direct part of `dh_{t−1}` (`[rows, H]`).
    fn backward(
        &self,
        t: usize,
        steps: usize,
        h: usize,
        dgi: &mut [f32],
        dgh_t: &mut [f32],
        dnext_all: &mut [f32],
    ) {
        for b in 0..self.dh.len() / h {
            let m = self.mask[b * steps + t];
            let gi_row = (b * steps + t) * 3 * h;
            let dyb = &self.dy[(b * steps + t) * h..(b * steps + t + 1) * h];
            let k0 = b * h;
            let (rr, zz, nn, gg) = (
                &self.r[k0..k0 + h],
                &self.z[k0..k0 + h],
                &self.n[k0..k0 + h],
                &self.ghn[k0..k0 + h],
            );
            let hp = &self.hprev[k0..k0 + h];
            let dhb = &self.dh[k0..k0 + h];
            let dnext = &mut dnext_all[k0..k0 + h];
            let (dgi_r, dgi_zn) = dgi[gi_row..gi_row + 3 * h].split_at_mut(h);
            let (dgi_z, dgi_n) = dgi_zn.split_at_mut(h);
            let (dgh_r, dgh_zn) = dgh_t[b * 3 * h..(b + 1) * 3 * h].split_at_mut(h);
            let (dgh_z, dgh_n) = dgh_zn.split_at_mut(h);
            for j in 0..h {
                let dh = dhb[j] + dyb[j];
                let (r, z, n, ghn) = (rr[j], zz[j], nn[j], gg[j]);
                let dh_new = m * dh;
                let dn = dh_new * (1.0 - z);
                let dz = dh_new * (hp[j] - n);
                let dan = dn * (1.0 - n * n);
                let dr = dan * ghn;
                let dar = dr * r * (1.0 - r);
                let daz = dz * z * (1.0 - z);
                dgi_r[j] = dar;
                dgi_z[j] = daz;
                dgi_n[j] = dan;
                dgh_r[j] = dar;
                dgh_z[j] = daz;
                dgh_n[j] = dan * r;
                // Direct paths to h_{t−1}: the carried state (masked) and z ⊙ h_{t−1}.
                dnext[j] = (1.0 - m) * dh + dh_new * z;
            }
        }
    }
}

impl Gru {
    /// Allocates `name.weight_ih`, `name.weight_hh`, `name.bias_ih`, `name.bias_hh`.
    pub fn new(arena: &mut ParamArena, name: &str, in_dim: usize, hidden: usize) -> Self {
        let w_ih = arena.alloc(format!("{name}.weight_ih"), &[3 * hidden, in_dim]);
        let w_hh = arena.alloc(format!("{name}.weight_hh"), &[3 * hidden, hidden]);
        let b_ih = arena.alloc(format!("{name}.bias_ih"), &[3 * hidden]);
        let b_hh = arena.alloc(format!("{name}.bias_hh"), &[3 * hidden]);
        Gru { in_dim, hidden, w_ih, w_hh, b_ih, b_hh }
    }

    /// PyTorch's default: every weight and bias `U(−1/√H, 1/√H)`.
    pub fn init_torch_default(&self, data: &mut [f32], rng: &mut Rng) {
        let bound = 1.0 / (self.hidden as f32).sqrt();
        self.init(data, Init::Uniform { bound }, rng);
    }

    /// Initialises both weight matrices and biases with `init` (fan-in of each matrix).
    pub fn init(&self, data: &mut [f32], init: Init, rng: &mut Rng) {
        let (w, b) = two_mut(data, self.w_ih, self.b_ih);
        init.fill(w, b, self.in_dim, rng);
        let (w, b) = two_mut(data, self.w_hh, self.b_hh);
        init.fill(w, b, self.hidden, rng);
    }

    /// A cache for sequences of up to `max_batch` rows and `max_steps` steps.
    pub fn cache(&self, max_batch: usize, max_steps: usize) -> GruCache {
        let (b, t, h) = (max_batch, max_steps, self.hidden);
        GruCache {
            max_batch: b,
            max_steps: t,
            batch: 0,
            steps: 0,
            gi: vec![0.0; b * t * 3 * h],
            hs: vec![0.0; (t + 1) * b * h],
            r: vec![0.0; t * b * h],
            z: vec![0.0; t * b * h],
            n: vec![0.0; t * b * h],
            ghn: vec![0.0; t * b * h],
            gh: vec![0.0; b * 3 * h],
            dgh: vec![0.0; t * b * 3 * h],
            dh: vec![0.0; b * h],
            dh_next: vec![0.0; b * h],
            mask: vec![0.0; b * t],
        }
    }

    /// Runs the GRU over `x[B, T, in]` from `h0[B, H]` (`None` = zeros) with validity mask
    /// `mask[B, T]` (`None` = all valid). Writes `y[B, T, H]`, the hidden state after each step.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        p: &[f32],
        x: &[f32],
        h0: Option<&[f32]>,
        mask: Option<&[f32]>,
        batch: usize,
        steps: usize,
        y: &mut [f32],
        c: &mut GruCache,
    ) {
        assert!(batch <= c.max_batch && steps <= c.max_steps, "Gru::forward: cache too small");
        let h = self.hidden;
        let bh = batch * h;
        c.batch = batch;
        c.steps = steps;
        match mask {
            Some(m) => c.mask[..batch * steps].copy_from_slice(&m[..batch * steps]),
            None => c.mask[..batch * steps].fill(1.0),
        }
        // Input projection for every (row, step) at once: gi = X · W_ihᵀ + b_ih.
        let gi = &mut c.gi[..batch * steps * 3 * h];
        fill_rows(gi, self.b_ih.of(p));
        matmul(gi, x, Trans::N, self.w_ih.of(p), Trans::T, batch * steps, self.in_dim, 3 * h, true);
        match h0 {
            Some(h0) => c.hs[..bh].copy_from_slice(&h0[..bh]),
            None => c.hs[..bh].fill(0.0),
        }
        for t in 0..steps {
            self.forward_step(p, t, c);
        }
        // y[b, t] = hs[t + 1][b]
        for b in 0..batch {
            for t in 0..steps {
                let src = &c.hs[(t + 1) * bh + b * h..(t + 1) * bh + (b + 1) * h];
                y[(b * steps + t) * h..(b * steps + t + 1) * h].copy_from_slice(src);
            }
        }
    }

    /// Step `t` of [`Gru::forward`]: the recurrent projection `gh = h_{t−1} · W_hhᵀ + b_hh`,
    /// then the gates and `h_t` for every row (kept in `c` for the backward pass).
    #[inline]
    fn forward_step(&self, p: &[f32], t: usize, c: &mut GruCache) {
        let (batch, steps, h) = (c.batch, c.steps, self.hidden);
        let bh = batch * h;
        let (prev_all, next_all) = c.hs.split_at_mut((t + 1) * bh);
        let hprev = &prev_all[t * bh..];
        let hnext = &mut next_all[..bh];
        let gh = &mut c.gh[..batch * 3 * h];
        fill_rows(gh, self.b_hh.of(p));
        matmul(gh, hprev, Trans::N, self.w_hh.of(p), Trans::T, batch, h, 3 * h, true);
        let o = t * bh;
        for b in 0..batch {
            let m = c.mask[b * steps + t];
            // Row slices of exactly H elements, so the gate loop has no bounds checks and
            // compiles to SIMD (the fastmath sigmoid/tanh are branch-free).
            let gib = &c.gi[(b * steps + t) * 3 * h..(b * steps + t + 1) * 3 * h];
            let (gi_r, gi_zn) = gib.split_at(h);
            let (gi_z, gi_n) = gi_zn.split_at(h);
            let ghb = &gh[b * 3 * h..(b + 1) * 3 * h];
            let (gh_r, gh_zn) = ghb.split_at(h);
            let (gh_z, gh_n) = gh_zn.split_at(h);
            let hp = &hprev[b * h..(b + 1) * h];
            let k0 = o + b * h;
            let rr = &mut c.r[k0..k0 + h];
            let zz = &mut c.z[k0..k0 + h];
            let nn = &mut c.n[k0..k0 + h];
            let gg = &mut c.ghn[k0..k0 + h];
            let hn = &mut hnext[b * h..(b + 1) * h];
            for j in 0..h {
                let r = sigmoid(gi_r[j] + gh_r[j]);
                let z = sigmoid(gi_z[j] + gh_z[j]);
                let ghn = gh_n[j];
                let n = crate::fastmath::tanh(gi_n[j] + r * ghn);
                let new = (1.0 - z) * n + z * hp[j];
                rr[j] = r;
                zz[j] = z;
                nn[j] = n;
                gg[j] = ghn;
                hn[j] = if m > 0.0 { new } else { hp[j] };
            }
        }
    }

    /// BPTT for the last [`Gru::forward`]: given `dy[B, T, H]` (gradient on every output) and
    /// optionally `dh_last[B, H]` (gradient on the final hidden state), accumulates parameter
    /// gradients into `g`, and writes `dx[B, T, in]` and `dh0[B, H]` when asked.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        g: &mut [f32],
        x: &[f32],
        dy: &[f32],
        dh_last: Option<&[f32]>,
        c: &mut GruCache,
        dx: Option<&mut [f32]>,
        dh0: Option<&mut [f32]>,
    ) {
        let bh = c.batch * self.hidden;
        match dh_last {
            Some(d) => c.dh[..bh].copy_from_slice(&d[..bh]),
            None => c.dh[..bh].fill(0.0),
        }
        // The forward pass's input projections are no longer needed: reuse gi for dGI.
        for t in (0..c.steps).rev() {
            self.backward_step(p, dy, t, c);
        }
        self.recurrent_param_grads(g, c);
        self.input_grads(p, g, x, c, dx);
        if let Some(dh0) = dh0 {
            dh0[..bh].copy_from_slice(&c.dh[..bh]);
        }
    }

    /// Step `t` of [`Gru::backward`]: the gate gradients (`dGI` into `gi`, `dGH_t` into `dgh`)
    /// and `dh_{t−1}`, which becomes the running hidden-state gradient.
    #[inline]
    fn backward_step(&self, p: &[f32], dy: &[f32], t: usize, c: &mut GruCache) {
        let (batch, steps, h) = (c.batch, c.steps, self.hidden);
        let bh = batch * h;
        let o = t * bh;
        let hprev = &c.hs[t * bh..(t + 1) * bh];
        let dgh_t = &mut c.dgh[t * batch * 3 * h..(t + 1) * batch * 3 * h];
        let rows = GateRows {
            mask: &c.mask[..batch * steps],
            dy: &dy[..batch * steps * h],
            r: &c.r[o..o + bh],
            z: &c.z[o..o + bh],
            n: &c.n[o..o + bh],
            ghn: &c.ghn[o..o + bh],
            hprev,
            dh: &c.dh[..bh],
        };
        let (gi, dnext) = (&mut c.gi[..batch * steps * 3 * h], &mut c.dh_next[..bh]);
        // The gate loop's rows are independent: two halves in parallel when large enough
        // (each element's arithmetic is the same either way).
        let half = batch / 2;
        if batch * h >= GATE_PAR_MIN_ELEMS && half > 0 {
            let (ra, rb) = rows.split_at(half, steps, h);
            let (gia, gib) = gi.split_at_mut(half * steps * 3 * h);
            let (dga, dgb) = dgh_t.split_at_mut(half * 3 * h);
            let (dna, dnb) = dnext.split_at_mut(half * h);
            crate::parallel::join(
                || ra.backward(t, steps, h, gia, dga, dna),
                || rb.backward(t, steps, h, gib, dgb, dnb),
            );
        } else {
            rows.backward(t, steps, h, gi, dgh_t, dnext);
        }
        // Through the recurrent product: dh_{t−1} += dGH_t · W_hh.
        let whh = self.w_hh.of(p);
        matmul(&mut c.dh_next[..bh], dgh_t, Trans::N, whh, Trans::N, batch, 3 * h, h, true);
        std::mem::swap(&mut c.dh, &mut c.dh_next);
    }

    /// `dW_hh += Σ_t dGH_tᵀ · h_{t−1}` and `db_hh += Σ_t dGH_t`, one product over all steps.
    fn recurrent_param_grads(&self, g: &mut [f32], c: &GruCache) {
        let (batch, steps, h) = (c.batch, c.steps, self.hidden);
        let (gw, gb) = two_mut(g, self.w_hh, self.b_hh);
        // hs[0..T] is [T·B, H] time-major like dgh.
        let dgh = &c.dgh[..steps * batch * 3 * h];
        let hs = &c.hs[..steps * batch * h];
        matmul(gw, dgh, Trans::T, hs, Trans::N, 3 * h, steps * batch, h, true);
        add_rows(gb, dgh);
    }

    /// `dW_ih += dGIᵀ · X`, `db_ih += Σ dGI`, and `dx = dGI · W_ih` when asked.
    fn input_grads(
        &self,
        p: &[f32],
        g: &mut [f32],
        x: &[f32],
        c: &GruCache,
        dx: Option<&mut [f32]>,
    ) {
        let (rows, h, in_dim) = (c.batch * c.steps, self.hidden, self.in_dim);
        let dgi = &c.gi[..rows * 3 * h];
        let (gw, gb) = two_mut(g, self.w_ih, self.b_ih);
        matmul(gw, dgi, Trans::T, x, Trans::N, 3 * h, rows, in_dim, true);
        add_rows(gb, dgi);
        if let Some(dx) = dx {
            matmul(dx, dgi, Trans::N, self.w_ih.of(p), Trans::N, rows, 3 * h, in_dim, false);
        }
    }

    /// One step from an explicit hidden state, forward only (acting): `h_out = GRU(x, h)`.
    /// Uses `c` as scratch (needs capacity for `batch` rows and one step).
    pub fn step(
        &self,
        p: &[f32],
        x: &[f32],
        h: &[f32],
        batch: usize,
        h_out: &mut [f32],
        c: &mut GruCache,
    ) {
        self.forward(p, x, Some(h), None, batch, 1, h_out, c);
    }
}
