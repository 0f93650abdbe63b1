//! One minibatch training step of the whole ensemble ([`EnsembleTrainer`]), the holdout MSE
//! and the elites' choice.

use maple_nn::Adam;
use rayon::prelude::*;

use crate::config::DynamicsConfig;
use crate::data::Index;
use crate::error::Result;
use crate::net::{Layout, MemberWork, Net};

/// One minibatch training step of the whole ensemble, the step [`fit`](crate::fit()) repeats: every member,
/// in parallel, gathers its own rows of the (standardised) inputs and targets, runs forward,
/// the Gaussian NLL with the soft log-variance bounds and the per-layer L2 decay, backward and
/// its own Adam step; then the shared log-variance bounds take one Adam step on the sum of the
/// members' gradients (in member order) plus the bound regulariser. Built on its own
/// ([`EnsembleTrainer::new`]) it holds a freshly initialised ensemble, for benchmarks
/// (`maple bench`'s `ensemble_train`) and tests of the step alone.
pub struct EnsembleTrainer {
    pub(crate) layout: Layout,
    pub(crate) net: Net,
    decay: Vec<f32>,
    reg: f32,
    works: Vec<MemberWork>,
    pub(crate) adams: Vec<Adam>,
    pub(crate) adam_max: Adam,
    pub(crate) adam_min: Adam,
    gmax: Vec<f32>,
    gmin: Vec<f32>,
    losses: Vec<f32>,
}

impl std::fmt::Debug for EnsembleTrainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnsembleTrainer")
            .field("members", &self.net.members)
            .finish_non_exhaustive()
    }
}

impl EnsembleTrainer {
    /// `cfg`'s ensemble for `obs_dim`-dimensional observations and `act_dim` actions (inputs
    /// `S + A`, targets `1 + S`), initialised as [`fit`](crate::fit()) initialises it (stream 1 of
    /// `cfg.seed`), with buffers for minibatches of up to `batch` rows per member.
    pub fn new(cfg: &DynamicsConfig, obs_dim: usize, act_dim: usize, batch: usize) -> Result<Self> {
        cfg.validate()?;
        Ok(Self::from_net(Net::initialised(cfg, obs_dim, act_dim), cfg, batch))
    }

    fn from_net(net: Net, cfg: &DynamicsConfig, batch: usize) -> Self {
        let layout = net.layout.clone();
        let (k, ml, o_dim) = (net.members, layout.member_len, layout.out_dim);
        EnsembleTrainer {
            works: (0..k).map(|_| MemberWork::new(&layout, batch)).collect(),
            adams: (0..k).map(|_| Adam::new(cfg.optimizer, ml)).collect(),
            adam_max: Adam::new(cfg.optimizer, o_dim),
            adam_min: Adam::new(cfg.optimizer, o_dim),
            gmax: vec![0.0; o_dim],
            gmin: vec![0.0; o_dim],
            losses: vec![0.0; k],
            decay: cfg
                .hidden_decay
                .iter()
                .copied()
                .chain([cfg.mean_decay, cfg.logvar_decay])
                .collect(),
            reg: cfg.logvar_bound_reg,
            layout,
            net,
        }
    }

    /// Members.
    pub fn members(&self) -> usize {
        self.net.members
    }

    /// One step: member `e` trains on the rows `rows[e][range]` (at most the construction's
    /// `batch`) of `x` `[n, S + A]` (standardised inputs) and `y` `[n, 1 + S]`. Allocates
    /// nothing. Returns each member's loss (NLL + decay) before the step.
    ///
    /// # Panics
    /// If `rows` does not have one list per member, or `range` holds more rows than the buffers.
    pub fn step<R: AsRef<[Index]> + Sync>(
        &mut self,
        x: &[f32],
        y: &[f32],
        rows: &[R],
        range: std::ops::Range<usize>,
    ) -> &[f32] {
        assert_eq!(rows.len(), self.net.members, "one row list per member");
        let b = range.len();
        let (i_dim, o_dim) = (self.layout.in_dim, self.layout.out_dim);
        {
            let Net { params, max_logvar, min_logvar, .. } = &mut self.net;
            let (mx, mn) = (&max_logvar[..], &min_logvar[..]);
            let (lay, dec) = (&self.layout, &self.decay[..]);
            self.works
                .par_iter_mut()
                .zip(params.par_chunks_mut(lay.member_len))
                .zip(self.adams.par_iter_mut())
                .zip(rows.par_iter())
                .zip(self.losses.par_iter_mut())
                .for_each(|((((w, p), adam), ix), loss)| {
                    for (r, &row) in ix.as_ref()[range.clone()].iter().enumerate() {
                        let row = row as usize;
                        w.x[r * i_dim..(r + 1) * i_dim]
                            .copy_from_slice(&x[row * i_dim..(row + 1) * i_dim]);
                        w.y[r * o_dim..(r + 1) * o_dim]
                            .copy_from_slice(&y[row * o_dim..(row + 1) * o_dim]);
                    }
                    w.forward(lay, p, mx, mn, b);
                    *loss = w.loss(lay, mx, mn, b);
                    w.backward(lay, p, dec, b);
                    adam.step(p, &w.grad);
                });
        }
        // Shared bounds: Σ over members in member order (deterministic), + the regulariser.
        self.gmax.fill(self.reg);
        self.gmin.fill(-self.reg);
        for w in &self.works {
            self.gmax.iter_mut().zip(&w.dmax).for_each(|(g, d)| *g += d);
            self.gmin.iter_mut().zip(&w.dmin).for_each(|(g, d)| *g += d);
        }
        self.adam_max.step(&mut self.net.max_logvar, &self.gmax);
        self.adam_min.step(&mut self.net.min_logvar, &self.gmin);
        &self.losses
    }
}

/// `[member]` MSE of `mean` `[K, h, O]` against `y` `[h, O]` (mean over rows and dims, f64 sums).
pub(crate) fn holdout_mse(mean: &[f32], y: &[f32], k: usize, h: usize, o: usize) -> Vec<f32> {
    (0..k)
        .map(|e| {
            let m = &mean[e * h * o..(e + 1) * h * o];
            let s: f64 = m.iter().zip(&y[..h * o]).map(|(p, t)| ((p - t) as f64).powi(2)).sum();
            (s / (h * o) as f64) as f32
        })
        .collect()
}

/// Indices of the `count` smallest values, smallest first (ties: lower index first; NaN last).
pub(crate) fn lowest(values: &[f32], count: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]).then(a.cmp(&b)));
    order.truncate(count);
    order
}

#[cfg(test)]
mod tests;
