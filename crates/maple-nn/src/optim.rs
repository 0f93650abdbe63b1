//! Optimisers and parameter-space utilities: Adam/AdamW (PyTorch's update rule, every constant
//! explicit), global gradient-norm clipping, Polyak averaging.

use crate::NnError;

/// Adam hyper-parameters. No field has a hidden default: build one with every value, or with
/// [`AdamConfig::torch_adam`] whose values are spelled out in its doc.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// First-moment decay β₁.
    pub beta1: f32,
    /// Second-moment decay β₂.
    pub beta2: f32,
    /// Denominator term ε (added to `√v̂`).
    pub eps: f32,
    /// Weight decay coefficient (0 = none).
    pub weight_decay: f32,
    /// `true`: AdamW's decoupled decay `p ← p·(1 − lr·wd)`; `false`: classic L2, `g ← g + wd·p`.
    pub decoupled: bool,
}

impl AdamConfig {
    /// `torch.optim.Adam(lr)` : β = (0.9, 0.999), ε = 1e−8, no weight decay.
    pub fn torch_adam(lr: f32) -> Self {
        AdamConfig { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0, decoupled: false }
    }
    /// `torch.optim.AdamW(lr, weight_decay=wd)`: β = (0.9, 0.999), ε = 1e−8, decoupled decay.
    pub fn torch_adamw(lr: f32, wd: f32) -> Self {
        AdamConfig { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: wd, decoupled: true }
    }
}

/// Everything [`Adam::step`] reads besides the parameters and gradients: the hyper-parameters,
/// both moment buffers and the step count (which sets the bias corrections). Exported by
/// [`Adam::state`] and restored by [`Adam::set_state`] so training resumes bitwise.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamState {
    /// Hyper-parameters.
    pub cfg: AdamConfig,
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

/// Adam state over one contiguous parameter buffer (usually a whole arena or one slot range).
#[derive(Clone, Debug)]
pub struct Adam {
    /// Hyper-parameters.
    pub cfg: AdamConfig,
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

impl Adam {
    /// Zero moments for `n` parameters.
    pub fn new(cfg: AdamConfig, n: usize) -> Self {
        Adam { cfg, m: vec![0.0; n], v: vec![0.0; n], t: 0 }
    }

    /// Number of parameters this optimiser updates.
    pub fn len(&self) -> usize {
        self.m.len()
    }

    /// Whether it updates no parameter.
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// A copy of the full optimiser state (for training-state files).
    pub fn state(&self) -> AdamState {
        AdamState { cfg: self.cfg, m: self.m.clone(), v: self.v.clone(), t: self.t }
    }

    /// Replaces the whole state (hyper-parameters included) with `state`. Both moment buffers
    /// must have this optimiser's length; otherwise nothing changes and the error says which
    /// length was found.
    pub fn set_state(&mut self, state: AdamState) -> Result<(), NnError> {
        let n = self.m.len();
        for (what, len) in [("first moments", state.m.len()), ("second moments", state.v.len())] {
            if len != n {
                return Err(NnError::Layout(format!(
                    "Adam state: {what} hold {len} values, the optimiser updates {n} parameters"
                )));
            }
        }
        let AdamState { cfg, m, v, t } = state;
        *self = Adam { cfg, m, v, t };
        Ok(())
    }

    /// One update of `params` from `grads` (same length as the state). Large buffers are updated
    /// in parallel chunks when called outside a rayon task; the update is element-wise, so the
    /// result is bitwise the same either way.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        assert_eq!(params.len(), self.m.len(), "Adam: parameter count changed");
        assert_eq!(grads.len(), self.m.len(), "Adam: gradient count mismatch");
        self.t += 1;
        let c = self.cfg;
        let bc1 = 1.0 - (c.beta1 as f64).powi(self.t as i32);
        let bc2 = 1.0 - (c.beta2 as f64).powi(self.t as i32);
        let k = AdamKernel {
            c,
            step_size: (c.lr as f64 / bc1) as f32,
            bc2_sqrt: bc2.sqrt() as f32,
            decay: if c.decoupled { 1.0 - c.lr * c.weight_decay } else { 1.0 },
            l2: if c.decoupled { 0.0 } else { c.weight_decay },
        };
        const CHUNK: usize = 1 << 15;
        if params.len() >= 4 * CHUNK
            && rayon::current_num_threads() > 1
            && rayon::current_thread_index().is_none()
        {
            use rayon::prelude::*;
            params
                .par_chunks_mut(CHUNK)
                .zip(grads.par_chunks(CHUNK))
                .zip(self.m.par_chunks_mut(CHUNK).zip(self.v.par_chunks_mut(CHUNK)))
                .for_each(|((p, g), (m, v))| k.apply(p, g, m, v));
        } else {
            k.apply(params, grads, &mut self.m, &mut self.v);
        }
    }
}

/// The per-element Adam update with this step's bias corrections folded in.
#[derive(Clone, Copy)]
struct AdamKernel {
    c: AdamConfig,
    step_size: f32,
    bc2_sqrt: f32,
    decay: f32,
    l2: f32,
}

impl AdamKernel {
    #[inline]
    fn apply(&self, params: &mut [f32], grads: &[f32], m: &mut [f32], v: &mut [f32]) {
        let c = self.c;
        for i in 0..params.len() {
            let g = grads[i] + self.l2 * params[i];
            let mi = c.beta1 * m[i] + (1.0 - c.beta1) * g;
            let vi = c.beta2 * v[i] + (1.0 - c.beta2) * g * g;
            m[i] = mi;
            v[i] = vi;
            let denom = vi.sqrt() / self.bc2_sqrt + c.eps;
            params[i] = params[i] * self.decay - self.step_size * mi / denom;
        }
    }
}

/// The global L2 norm of `grads`.
pub fn grad_norm(grads: &[f32]) -> f32 {
    grads.iter().map(|&g| (g as f64) * (g as f64)).sum::<f64>().sqrt() as f32
}

/// Rescales `grads` so its global L2 norm is at most `max_norm` (PyTorch's `clip_grad_norm_`,
/// factor `max_norm / (norm + 1e−6)`). Returns the norm before clipping.
pub fn clip_grad_norm(grads: &mut [f32], max_norm: f32) -> f32 {
    let norm = grad_norm(grads);
    if norm > max_norm {
        let s = max_norm / (norm + 1e-6);
        grads.iter_mut().for_each(|g| *g *= s);
    }
    norm
}

/// Polyak averaging `target ← (1 − τ)·target + τ·source`.
pub fn polyak(target: &mut [f32], source: &[f32], tau: f32) {
    assert_eq!(target.len(), source.len(), "polyak: length mismatch");
    for (t, &s) in target.iter_mut().zip(source) {
        *t += tau * (s - *t);
    }
}

#[cfg(test)]
mod tests;
