//! The ensemble network: K members, each `in → hidden ×L (swish) → [mean | raw log-variance]`,
//! and the two ways to run it — the training pass (one member, its own minibatch, activations
//! kept for backward) and the blocked inference pass (every member on the same rows, forward
//! only, cache-resident blocks, no activations kept).
//!
//! Parameter layout: each member's parameters are one contiguous run of `member_len` floats
//! (`h0.weight, h0.bias, …, head.weight, head.bias`), members one after another. The mean head
//! and the separate log-variance head of the reference (two `Linear(hidden → 1+S)` reading the
//! last hidden layer) are stored as one `[2·out, hidden]` matrix — rows `0..out` the mean head,
//! rows `out..2·out` the log-variance head — so both run as one product; the result is the same
//! function and checkpoints still name them `mean.*` and `logvar.*`. Contiguous members let one
//! rayon task own a member's parameters, gradients and Adam state for a whole training step.
//! The learned log-variance bounds (`[out]` each, shared by all members) live outside.

use maple_core::Rng;

use crate::DynamicsConfig;
use maple_nn::{Init, Linear, ParamArena, Slot, Trans, matmul};
use rayon::prelude::*;

/// Rows per inference task. 128 rows × 200 units × 4 B = 100 KB per activation buffer, so a
/// task's two buffers and a 160 KB weight matrix stay in a 512 KB L2; 20 members × 50,000 rows
/// make 7,820 tasks, plenty to balance any thread count.
pub(crate) const INFER_BLOCK: usize = 128;

/// Where one member's tensors sit inside its `member_len` floats.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Layout {
    pub in_dim: usize,
    pub out_dim: usize,
    pub hidden: usize,
    /// Hidden layers, slots relative to the member's first float.
    pub layers: Vec<Linear>,
    /// The joint head `[2·out, hidden]`: mean rows then raw log-variance rows.
    pub head: Linear,
    pub member_len: usize,
}

impl Layout {
    pub fn new(in_dim: usize, out_dim: usize, hidden: usize, n_layers: usize) -> Self {
        let mut arena = ParamArena::new();
        let mut layers = Vec::with_capacity(n_layers);
        let mut d = in_dim;
        for l in 0..n_layers {
            layers.push(Linear::new(&mut arena, &format!("h{l}"), d, hidden));
            d = hidden;
        }
        let head = Linear::new(&mut arena, "head", hidden, 2 * out_dim);
        Layout { in_dim, out_dim, hidden, layers, head, member_len: arena.len() }
    }

    /// The mean head's weight rows inside the joint head weight.
    pub fn mean_weight(&self) -> Slot {
        Slot { offset: self.head.weight.offset, len: self.out_dim * self.hidden }
    }
    /// The log-variance head's weight rows.
    pub fn logvar_weight(&self) -> Slot {
        let len = self.out_dim * self.hidden;
        Slot { offset: self.head.weight.offset + len, len }
    }
    /// The mean head's bias.
    pub fn mean_bias(&self) -> Slot {
        Slot { offset: self.head.bias.offset, len: self.out_dim }
    }
    /// The log-variance head's bias.
    pub fn logvar_bias(&self) -> Slot {
        Slot { offset: self.head.bias.offset + self.out_dim, len: self.out_dim }
    }
}

use maple_nn::fastmath::{exp, sigmoid};

/// `ln(1 + e^x)`, branch-free and vectorisable: `max(x, 0) + ln(1 + e^{−|x|})` with the fast
/// `exp` and a short series for `ln(1 + u)`, `u ∈ (0, 1]` (absolute error < 1e−7, tested).
#[inline(always)]
pub(crate) fn softplus(x: f32) -> f32 {
    let u = exp(-x.abs());
    x.max(0.0) + ln_1p_unit(u)
}

/// `ln(1 + u)` for `u ∈ [0, 1]`: `2·atanh(t)`, `t = u/(2 + u) ∈ [0, 1/3]`, odd series to t¹⁵.
#[inline(always)]
fn ln_1p_unit(u: f32) -> f32 {
    let t = u / (2.0 + u);
    let t2 = t * t;
    let p = 1.0 / 15.0;
    let p = p * t2 + 1.0 / 13.0;
    let p = p * t2 + 1.0 / 11.0;
    let p = p * t2 + 1.0 / 9.0;
    let p = p * t2 + 1.0 / 7.0;
    let p = p * t2 + 1.0 / 5.0;
    let p = p * t2 + 1.0 / 3.0;
    let p = p * t2 + 1.0;
    2.0 * t * p
}

/// The reference's soft bound of a raw log-variance: `up = max − softplus(max − raw)`, then
/// `min + softplus(up − min)`. Lies in `[min, max + softplus(min − max)]` (`min` itself only
/// where the softplus underflows in f32).
#[inline(always)]
pub(crate) fn clamp_logvar(raw: f32, max: f32, min: f32) -> f32 {
    let up = max - softplus(max - raw);
    min + softplus(up - min)
}

/// Swish forward keeping what backward needs: `s = sigmoid(x)`, `y = x·s`.
#[inline]
fn swish_keep(x: &mut [f32], sig: &mut [f32]) {
    for (v, s) in x.iter_mut().zip(sig.iter_mut()) {
        let sg = sigmoid(*v);
        *s = sg;
        *v *= sg;
    }
}

/// Swish in place (inference): `x ← x·sigmoid(x)`, the same arithmetic as [`swish_keep`].
#[inline]
fn swish(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v *= sigmoid(*v);
    }
}

/// The parameters of all members and the shared log-variance bounds.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Net {
    pub layout: Layout,
    pub members: usize,
    /// `[members · member_len]`.
    pub params: Vec<f32>,
    /// `[out]` learned upper bound.
    pub max_logvar: Vec<f32>,
    /// `[out]` learned lower bound.
    pub min_logvar: Vec<f32>,
}

impl Net {
    /// `cfg`'s network for `obs_dim`-dimensional observations and `act_dim` actions (inputs
    /// `S + A`, targets `1 + S`), initialised as the fit initialises it (stream 1 of
    /// `cfg.seed`).
    pub fn initialised(cfg: &DynamicsConfig, obs_dim: usize, act_dim: usize) -> Self {
        let layout =
            Layout::new(obs_dim + act_dim, 1 + obs_dim, cfg.hidden_units, cfg.hidden_layers);
        let mut net = Net::zeros(layout, cfg.members, cfg.max_logvar_init, cfg.min_logvar_init);
        net.init(cfg.init, &Rng::new(cfg.seed).fork(1));
        net
    }

    /// Zero parameters, bounds at their initial values.
    pub fn zeros(layout: Layout, members: usize, max_init: f32, min_init: f32) -> Self {
        let o = layout.out_dim;
        Net {
            params: vec![0.0; members * layout.member_len],
            layout,
            members,
            max_logvar: vec![max_init; o],
            min_logvar: vec![min_init; o],
        }
    }

    /// Initialises member `e` from `rng.fork(e)`: a member's weights do not depend on how many
    /// members there are. Layers in order, each `init.fill(weight, bias, fan_in)`.
    pub fn init(&mut self, init: Init, rng: &Rng) {
        let ml = self.layout.member_len;
        for (e, p) in self.params.chunks_exact_mut(ml).enumerate() {
            let mut r = rng.fork(e as u64);
            for l in self.layout.layers.iter().chain([&self.layout.head]) {
                let (w, b) = maple_nn::two_mut(p, l.weight, l.bias);
                init.fill(w, b, l.in_dim, &mut r);
            }
        }
    }

    /// Member `e`'s parameters.
    pub fn member(&self, e: usize) -> &[f32] {
        let ml = self.layout.member_len;
        &self.params[e * ml..(e + 1) * ml]
    }

    /// Forward of member `e` on one block of `n ≤ INFER_BLOCK` rows (`x` `[n, in]`,
    /// standardised), writing mean `[n, out]` and bounded log-variance `[n, out]`. `a` and `b`
    /// are `[INFER_BLOCK, hidden]` scratch, `head` `[INFER_BLOCK, 2·out]`.
    ///
    /// With `transposed` ([`Net::transposed`]) the products read each weight as `[in, out]`
    /// (the `gemm` kernel's faster `NN` layout at these shapes). On the Zen 3 this was measured
    /// on, the results are bitwise those of the `[out, in]` path for blocks of 8 rows or more;
    /// for blocks of 1–7 rows `gemm`'s small-row kernel rounds differently (within 1e-5
    /// relative: `transposed_inference_matches_the_plain_path`). Either way a row's result
    /// depends only on its block, never on the thread count.
    #[allow(clippy::too_many_arguments)]
    fn forward_block(
        &self,
        e: usize,
        x: &[f32],
        n: usize,
        a: &mut Vec<f32>,
        b: &mut Vec<f32>,
        head: &mut [f32],
        mean: &mut [f32],
        logvar: &mut [f32],
        transposed: Option<&[f32]>,
    ) {
        let lay = &self.layout;
        let (h, o) = (lay.hidden, lay.out_dim);
        let p = match transposed {
            Some(t) => &t[e * lay.member_len..(e + 1) * lay.member_len],
            None => self.member(e),
        };
        let fwd = |l: &Linear, x: &[f32], y: &mut [f32]| match transposed {
            Some(_) => forward_nn(l, p, x, n, y),
            None => l.forward(p, x, n, y),
        };
        fwd(&lay.layers[0], x, a);
        swish(&mut a[..n * h]);
        for l in &lay.layers[1..] {
            fwd(l, &a[..n * h], b);
            swish(&mut b[..n * h]);
            std::mem::swap(a, b);
        }
        fwd(&lay.head, &a[..n * h], head);
        let (mx, mn) = (&self.max_logvar, &self.min_logvar);
        for ((row, m), v) in head[..n * 2 * o]
            .chunks_exact(2 * o)
            .zip(mean.chunks_exact_mut(o))
            .zip(logvar.chunks_exact_mut(o))
        {
            m.copy_from_slice(&row[..o]);
            for j in 0..o {
                v[j] = clamp_logvar(row[o + j], mx[j], mn[j]);
            }
        }
    }

    /// The fast inference path: every member on the same `n` standardised rows `x` `[n, in]`,
    /// writing means `[members, n, out]` and bounded log-variances `[members, n, out]` (target
    /// space, `[r, Δs]`). One rayon task per (member, block of [`INFER_BLOCK`] rows); each task
    /// runs the whole network on cache-resident buffers. Results do not depend on the thread
    /// count (every task is computed the same way whatever runs it).
    pub fn infer_normalized(&self, x: &[f32], n: usize, mean: &mut [f32], logvar: &mut [f32]) {
        self.infer_normalized_where(x, n, &vec![true; self.members], mean, logvar, None);
    }

    /// The parameters with every weight stored transposed, `[in, out]` (biases as they are),
    /// for the inference passes' `transposed` argument: worth it for a net that will run many
    /// forward passes without changing (a fitted ensemble).
    pub fn transposed(&self) -> Vec<f32> {
        let lay = &self.layout;
        let mut t = self.params.clone();
        for e in 0..self.members {
            let base = e * lay.member_len;
            for l in lay.layers.iter().chain(std::iter::once(&lay.head)) {
                let (i, o) = (l.in_dim, l.out_dim);
                let w = &self.params[base + l.weight.offset..base + l.weight.offset + i * o];
                let wt = &mut t[base + l.weight.offset..base + l.weight.offset + i * o];
                for r in 0..o {
                    for c in 0..i {
                        wt[c * o + r] = w[r * i + c];
                    }
                }
            }
        }
        t
    }

    /// [`Net::infer_normalized`] for the members `k` with `which[k]` only: their slots of
    /// `mean` / `logvar` are written exactly as by the all-member call, the others are left
    /// untouched (the rollout with a penalty over the elites needs no other member).
    pub fn infer_normalized_where(
        &self,
        x: &[f32],
        n: usize,
        which: &[bool],
        mean: &mut [f32],
        logvar: &mut [f32],
        transposed: Option<&[f32]>,
    ) {
        let lay = &self.layout;
        let (i, h, o) = (lay.in_dim, lay.hidden, lay.out_dim);
        let e = self.members;
        assert!(x.len() >= n * i && mean.len() >= e * n * o && logvar.len() >= e * n * o);
        assert_eq!(which.len(), e, "one flag per member");
        if n == 0 {
            return;
        }
        let mean = &mut mean[..e * n * o];
        let logvar = &mut logvar[..e * n * o];
        mean.par_chunks_mut(n * o)
            .zip(logvar.par_chunks_mut(n * o))
            .enumerate()
            .filter(|(k, _)| which[*k])
            .flat_map(|(k, (m, v))| {
                m.par_chunks_mut(INFER_BLOCK * o)
                    .zip(v.par_chunks_mut(INFER_BLOCK * o))
                    .enumerate()
                    .map(move |(j, (mb, vb))| (k, j, mb, vb))
            })
            .for_each_init(
                || {
                    (
                        vec![0.0f32; INFER_BLOCK * h],
                        vec![0.0f32; INFER_BLOCK * h],
                        vec![0.0f32; INFER_BLOCK * 2 * o],
                    )
                },
                |(a, b, head), (k, j, mb, vb)| {
                    let rows = mb.len() / o;
                    let r0 = j * INFER_BLOCK;
                    let x = &x[r0 * i..(r0 + rows) * i];
                    self.forward_block(k, x, rows, a, b, head, mb, vb, transposed);
                },
            );
    }

    /// Member `e` alone on `n` rows (blocked, serial), for per-row member selection.
    pub fn infer_member(
        &self,
        e: usize,
        x: &[f32],
        n: usize,
        mean: &mut [f32],
        logvar: &mut [f32],
        transposed: Option<&[f32]>,
    ) {
        let (i, h, o) = (self.layout.in_dim, self.layout.hidden, self.layout.out_dim);
        let mut a = vec![0.0f32; INFER_BLOCK * h];
        let mut b = vec![0.0f32; INFER_BLOCK * h];
        let mut head = vec![0.0f32; INFER_BLOCK * 2 * o];
        for r0 in (0..n).step_by(INFER_BLOCK) {
            let rows = (n - r0).min(INFER_BLOCK);
            self.forward_block(
                e,
                &x[r0 * i..(r0 + rows) * i],
                rows,
                &mut a,
                &mut b,
                &mut head,
                &mut mean[r0 * o..(r0 + rows) * o],
                &mut logvar[r0 * o..(r0 + rows) * o],
                transposed,
            );
        }
    }
}

/// [`Linear::forward`] with the weight read from a transposed copy `[in, out]` in `pt` (same
/// slots): bias rows first, then the product accumulated onto them, as `Linear::forward` does.
fn forward_nn(l: &Linear, pt: &[f32], x: &[f32], n: usize, y: &mut [f32]) {
    let y = &mut y[..n * l.out_dim];
    let b = l.bias.of(pt);
    for row in y.chunks_exact_mut(l.out_dim) {
        row.copy_from_slice(b);
    }
    matmul(y, x, Trans::N, l.weight.of(pt), Trans::N, n, l.in_dim, l.out_dim, true);
}

/// Per-member training buffers, sized for one minibatch, allocated once per fit.
#[derive(Clone, Debug)]
pub(crate) struct MemberWork {
    /// `[B, in]` gathered standardised inputs.
    pub x: Vec<f32>,
    /// `[B, out]` gathered targets.
    pub y: Vec<f32>,
    /// Per hidden layer `[B, hidden]`: post-activation outputs.
    pub post: Vec<Vec<f32>>,
    /// Per hidden layer `[B, hidden]`: `sigmoid(pre-activation)`.
    pub sig: Vec<Vec<f32>>,
    /// `[B, 2·out]` head output: mean then raw log-variance per row.
    pub head: Vec<f32>,
    /// `[B, out]` bounded log-variance.
    pub logvar: Vec<f32>,
    /// `[B, 2·out]` gradient of the head output.
    pub dhead: Vec<f32>,
    /// `[B, hidden]` gradient flowing back into a layer's output.
    pub dh: Vec<f32>,
    /// `[B, hidden]` gradient at a layer's pre-activation.
    pub dpre: Vec<f32>,
    /// `[member_len]` gradient of this member's parameters.
    pub grad: Vec<f32>,
    /// `[out]` this member's contribution to the bound gradients.
    pub dmax: Vec<f32>,
    /// `[out]`.
    pub dmin: Vec<f32>,
}

impl MemberWork {
    pub fn new(lay: &Layout, batch: usize) -> Self {
        let (i, h, o) = (lay.in_dim, lay.hidden, lay.out_dim);
        let l = lay.layers.len();
        MemberWork {
            x: vec![0.0; batch * i],
            y: vec![0.0; batch * o],
            post: vec![vec![0.0; batch * h]; l],
            sig: vec![vec![0.0; batch * h]; l],
            head: vec![0.0; batch * 2 * o],
            logvar: vec![0.0; batch * o],
            dhead: vec![0.0; batch * 2 * o],
            dh: vec![0.0; batch * h],
            dpre: vec![0.0; batch * h],
            grad: vec![0.0; lay.member_len],
            dmax: vec![0.0; o],
            dmin: vec![0.0; o],
        }
    }

    /// The training forward of one member on its `b` rows in `self.x`: fills `post`, `sig`,
    /// `head` and the bounded `logvar`.
    pub fn forward(&mut self, lay: &Layout, p: &[f32], max: &[f32], min: &[f32], b: usize) {
        let (h, o) = (lay.hidden, lay.out_dim);
        for (l, layer) in lay.layers.iter().enumerate() {
            let (done, rest) = self.post.split_at_mut(l);
            let input: &[f32] = if l == 0 { &self.x } else { &done[l - 1] };
            let out = &mut rest[0];
            layer.forward(p, input, b, out);
            swish_keep(&mut out[..b * h], &mut self.sig[l][..b * h]);
        }
        let last = &self.post[lay.layers.len() - 1];
        lay.head.forward(p, &last[..b * h], b, &mut self.head);
        for (row, v) in
            self.head[..b * 2 * o].chunks_exact(2 * o).zip(self.logvar.chunks_exact_mut(o))
        {
            for j in 0..o {
                v[j] = clamp_logvar(row[o + j], max[j], min[j]);
            }
        }
    }

    /// Loss `mean((μ − y)² e^{−lv}) + mean(lv)` over the `b·out` elements (the reference's
    /// per-member term), its gradient into `dhead` (mean part and, through the soft clamp, the
    /// raw log-variance part) and into `dmax`/`dmin` (overwritten). Returns the loss.
    pub fn loss(&mut self, lay: &Layout, max: &[f32], min: &[f32], b: usize) -> f32 {
        let o = lay.out_dim;
        let n = (b * o) as f64;
        let inv_n = (1.0 / n) as f32;
        self.dmax.fill(0.0);
        self.dmin.fill(0.0);
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for r in 0..b {
            let row = &self.head[r * 2 * o..(r + 1) * 2 * o];
            let drow = &mut self.dhead[r * 2 * o..(r + 1) * 2 * o];
            for j in 0..o {
                let (mu, raw) = (row[j], row[o + j]);
                let lv = self.logvar[r * o + j];
                let inv = exp(-lv);
                let err = mu - self.y[r * o + j];
                let e2i = err * err * inv;
                s1 += e2i as f64;
                s2 += lv as f64;
                drow[j] = 2.0 * err * inv * inv_n;
                let dlv = (1.0 - e2i) * inv_n;
                // Backward of clamp_logvar: lv = min + softplus(up − min),
                // up = max − softplus(max − raw).
                let s_up = sigmoid(max[j] - raw);
                let up = max[j] - softplus(max[j] - raw);
                let s_lo = sigmoid(up - min[j]);
                drow[o + j] = dlv * s_lo * s_up;
                self.dmax[j] += dlv * s_lo * (1.0 - s_up);
                self.dmin[j] += dlv * (1.0 - s_lo);
            }
        }
        ((s1 + s2) / n) as f32
    }

    /// Backward of [`MemberWork::forward`] from `dhead`: parameter gradients into `self.grad`
    /// (overwritten, plus the per-layer L2 terms `wd·W`).
    pub fn backward(&mut self, lay: &Layout, p: &[f32], decay: &[f32], b: usize) {
        let h = lay.hidden;
        self.grad.fill(0.0);
        let n_layers = lay.layers.len();
        lay.head.backward(
            p,
            &mut self.grad,
            &self.post[n_layers - 1][..b * h],
            &self.dhead,
            b,
            Some(&mut self.dh),
        );
        for l in (0..n_layers).rev() {
            // swish'(x) = s + y(1 − s) with s = sigmoid(x), y = x·s.
            for ((d, &g), (&s, &y)) in self.dpre[..b * h]
                .iter_mut()
                .zip(&self.dh[..b * h])
                .zip(self.sig[l][..b * h].iter().zip(&self.post[l][..b * h]))
            {
                *d = g * (s + y * (1.0 - s));
            }
            let input: &[f32] = if l == 0 { &self.x } else { &self.post[l - 1] };
            let dx = if l == 0 { None } else { Some(&mut self.dh[..]) };
            lay.layers[l].backward(p, &mut self.grad, input, &self.dpre, b, dx);
        }
        // L2 terms ∂(wd·½‖W‖²)/∂W = wd·W on weights only: hidden layers, mean rows, logvar rows.
        let slots =
            lay.layers.iter().map(|l| l.weight).chain([lay.mean_weight(), lay.logvar_weight()]);
        for (w, &wd) in slots.zip(decay) {
            if wd != 0.0 {
                for (g, &v) in self.grad[w.range()].iter_mut().zip(&p[w.range()]) {
                    *g += wd * v;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
