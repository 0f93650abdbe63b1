//! `Mlp`: a stack of [`Linear`] layers with a hidden activation and an output activation, and
//! the [`MlpCache`] of activations its backward pass needs (allocated once, reused every step).

use crate::activation::Activation;
use crate::arena::ParamArena;
use crate::init::Init;
use crate::linear::Linear;
use maple_core::Rng;

/// A multilayer perceptron definition (where its parameters live, and its activations).
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// The layers, input first.
    pub layers: Vec<Linear>,
    /// Activation after every layer but the last.
    pub hidden_act: Activation,
    /// Activation after the last layer.
    pub out_act: Activation,
}

/// Activations saved by [`Mlp::forward`] for [`Mlp::backward`], sized for a maximum batch.
#[derive(Clone, Debug, Default)]
pub struct MlpCache {
    /// Pre-activations per layer (`[batch, out_l]`), kept only where the activation needs them.
    pre: Vec<Vec<f32>>,
    /// Post-activations per layer (`[batch, out_l]`); the last one is the network's output.
    post: Vec<Vec<f32>>,
    /// Two scratch buffers for the gradient flowing backwards.
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
    batch: usize,
    cap: usize,
}

impl MlpCache {
    /// The output of the last forward pass, `[batch, out_dim]`.
    pub fn output(&self) -> &[f32] {
        let last = self.post.last().expect("MlpCache used before forward");
        &last[..self.batch * (last.len() / self.cap.max(1))]
    }

    /// The post-activation output of layer `i` from the last forward pass, `[batch, out_i]`.
    pub fn layer_output(&self, i: usize) -> &[f32] {
        let l = &self.post[i];
        &l[..self.batch * (l.len() / self.cap.max(1))]
    }

    /// Rows of the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }
}

impl Mlp {
    /// Builds `in → sizes[0] → … → sizes[last]`, naming layers `name.fc{i}`.
    pub fn new(
        arena: &mut ParamArena,
        name: &str,
        in_dim: usize,
        sizes: &[usize],
        hidden_act: Activation,
        out_act: Activation,
    ) -> Self {
        let mut layers = Vec::with_capacity(sizes.len());
        let mut d = in_dim;
        for (i, &s) in sizes.iter().enumerate() {
            layers.push(Linear::new(arena, &format!("{name}.fc{i}"), d, s));
            d = s;
        }
        Mlp { layers, hidden_act, out_act }
    }

    /// Input features.
    pub fn in_dim(&self) -> usize {
        self.layers[0].in_dim
    }

    /// Output features.
    pub fn out_dim(&self) -> usize {
        self.layers.last().map(|l| l.out_dim).unwrap_or(0)
    }

    /// Initialises every layer with `init`.
    pub fn init(&self, data: &mut [f32], init: Init, rng: &mut Rng) {
        for l in &self.layers {
            l.init(data, init, rng);
        }
    }

    fn act(&self, i: usize) -> Activation {
        if i + 1 == self.layers.len() { self.out_act } else { self.hidden_act }
    }

    /// A cache able to hold `max_batch` rows.
    pub fn cache(&self, max_batch: usize) -> MlpCache {
        let widest = self.layers.iter().map(|l| l.out_dim.max(l.in_dim)).max().unwrap_or(0);
        MlpCache {
            pre: self
                .layers
                .iter()
                .enumerate()
                .map(|(i, l)| {
                    if self.act(i).needs_input() {
                        vec![0.0; max_batch * l.out_dim]
                    } else {
                        Vec::new()
                    }
                })
                .collect(),
            post: self.layers.iter().map(|l| vec![0.0; max_batch * l.out_dim]).collect(),
            grad_a: vec![0.0; max_batch * widest],
            grad_b: vec![0.0; max_batch * widest],
            batch: 0,
            cap: max_batch,
        }
    }

    /// Runs the network on `x[batch, in]`; the result is `cache.output()`.
    pub fn forward<'c>(
        &self,
        p: &[f32],
        x: &[f32],
        batch: usize,
        cache: &'c mut MlpCache,
    ) -> &'c [f32] {
        assert!(batch <= cache.cap, "Mlp::forward: batch {batch} > cache capacity {}", cache.cap);
        cache.batch = batch;
        for (i, l) in self.layers.iter().enumerate() {
            let act = self.act(i);
            let n = batch * l.out_dim;
            let (done, rest) = cache.post.split_at_mut(i);
            let input: &[f32] = if i == 0 { x } else { &done[i - 1][..batch * l.in_dim] };
            let out = &mut rest[0][..n];
            if act.needs_input() {
                let pre = &mut cache.pre[i][..n];
                l.forward(p, input, batch, pre);
                act.forward(pre, out);
            } else {
                l.forward(p, input, batch, out);
                act.forward_inplace(out);
            }
        }
        let o = self.out_dim();
        &cache.post[self.layers.len() - 1][..batch * o]
    }

    /// Backpropagates `dy[batch, out]` (the gradient of the loss with respect to the output of
    /// the last forward pass), accumulating parameter gradients into `g` and writing the input
    /// gradient into `dx` when asked.
    pub fn backward(
        &self,
        p: &[f32],
        g: &mut [f32],
        x: &[f32],
        dy: &[f32],
        cache: &mut MlpCache,
        dx: Option<&mut [f32]>,
    ) {
        self.backward_impl(p, Some(g), x, dy, cache, dx)
    }

    /// Backpropagates to the input only: writes `dx` and computes no parameter gradient (a
    /// third less work than [`Mlp::backward`]).
    pub fn backward_input_only(&self, p: &[f32], dy: &[f32], cache: &mut MlpCache, dx: &mut [f32]) {
        self.backward_impl(p, None, &[], dy, cache, Some(dx))
    }

    fn backward_impl(
        &self,
        p: &[f32],
        mut g: Option<&mut [f32]>,
        x: &[f32],
        dy: &[f32],
        cache: &mut MlpCache,
        dx: Option<&mut [f32]>,
    ) {
        let batch = cache.batch;
        let nl = self.layers.len();
        let mut dx = dx;
        let MlpCache { pre, post, grad_a, grad_b, .. } = cache;
        for i in (0..nl).rev() {
            let l = &self.layers[i];
            let act = self.act(i);
            let n = batch * l.out_dim;
            // grad_a ← dL/d(pre-activation of layer i)
            let upstream: &[f32] = if i + 1 == nl { &dy[..n] } else { &grad_b[..n] };
            if act.needs_input() {
                act.backward(&pre[i][..n], &post[i][..n], upstream, &mut grad_a[..n]);
            } else {
                grad_a[..n].copy_from_slice(upstream);
                act.backward_inplace(&post[i][..n], &mut grad_a[..n]);
            }
            let input: &[f32] = if i == 0 { x } else { &post[i - 1][..batch * l.in_dim] };
            let target: Option<&mut [f32]> =
                if i > 0 { Some(&mut grad_b[..batch * l.in_dim]) } else { dx.as_deref_mut() };
            match (g.as_deref_mut(), target) {
                (Some(g), t) => l.backward(p, g, input, &grad_a[..n], batch, t),
                (None, Some(t)) => l.backward_input(p, &grad_a[..n], batch, t),
                (None, None) => {}
            }
        }
    }
}
