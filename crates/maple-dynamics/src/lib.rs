//! `maple-dynamics`: MAPLE's probabilistic dynamics ensemble.
//!
//! K Gaussian models of `[r, s′ − s]` given `[s, a]`, fitted on offline transitions exactly as
//! the official MAPLE code (a fork of MOPO/MBPO) does it: inputs standardised on the training
//! split, 4 × 200 swish layers per member, a mean head and a separate log-variance head,
//! log-variances softly bounded by learned per-dimension limits, per-layer L2 decay, Adam,
//! bootstrap minibatches, a holdout set for early stopping and elite selection. Then the two
//! things model rollouts need: predictions of every member on tens of thousands of states at
//! once (the hot loop of MAPLE), and the reward penalty `U(s, a)` (the default: the largest
//! std-vector norm over members).
//!
//! | piece | what |
//! |---|---|
//! | [`DynamicsConfig`] | every constant, defaults = official MAPLE; `validate()` |
//! | [`TrainingData`] | inputs/targets from [`maple_data::Transitions`], NaN/inf handling |
//! | [`fit`], [`FitReport`], [`FitObserver`] | the fit with progress hooks and its report |
//! | [`fit_resumable`] | the fit, checkpointed at epoch ends and resumed bitwise |
//! | [`Ensemble`] | predict (all members or one per row), sample, penalty, save/load |
//! | [`Prediction`] | reusable buffers of an all-member prediction (the rollout path) |
//! | [`Penalty`], [`MemberSet`] | max std norm, disagreement, ensemble std |
//! | [`fit_or_load`], [`fingerprint`] | reuse a fitted ensemble for the same data and config; resume an interrupted fit |
//!
//! Determinism: every random draw comes from [`DynamicsConfig::seed`] through a documented
//! split, and every parallel task (a member's training step, a (member, row-block) inference
//! task) is computed identically whatever thread runs it, so a fit is bitwise reproducible for
//! a seed, whatever the thread count. `docs/DYNAMICS.md` lists the model, the loss, the
//! fitting schedule and every deviation from the references.
//!
//! ```
//! use maple_data::Transitions;
//! use maple_dynamics::{DynamicsConfig, MemberSet, Penalty, Silent, TrainingData, fit};
//! use maple_core::Rng;
//!
//! // s' = 0.9·s + 0.5·a + noise, r = s: 1-d state, 1-d action.
//! let mut rng = Rng::new(0);
//! let n = 600;
//! let s: Vec<f32> = (0..n).map(|_| rng.normal()).collect();
//! let a: Vec<f32> = (0..n).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
//! let next: Vec<f32> = (0..n).map(|i| 0.9 * s[i] + 0.5 * a[i] + 0.05 * rng.normal()).collect();
//! let t = Transitions {
//!     obs_dim: 1,
//!     act_dim: 1,
//!     observations: s.clone(),
//!     actions: a.clone(),
//!     next_observations: next,
//!     rewards: s.clone(),
//!     terminals: vec![false; n],
//!     timeouts: vec![false; n],
//!     source_rows: (0..n).collect(),
//! };
//! let cfg = DynamicsConfig {
//!     members: 3,
//!     elites: 2,
//!     hidden_units: 16,
//!     hidden_layers: 2,
//!     hidden_decay: vec![2.5e-5, 5e-5],
//!     max_epochs: Some(5),
//!     ..DynamicsConfig::default()
//! };
//! let data = TrainingData::from_transitions(&t, false)?;
//! let (model, report) = fit(&data, &cfg, &mut Silent)?;
//! assert_eq!(report.elites.len(), 2);
//!
//! // Predict all members for 4 states and compute the official penalty.
//! let pred = model.predict(&s[..4], &a[..4], 4)?;
//! let mut u = vec![0.0; 4];
//! model.penalty(&pred, Penalty::MaxStdNorm { members: MemberSet::All }, &mut u)?;
//! assert!(u.iter().all(|u| u.is_finite() && *u > 0.0));
//! # Ok::<(), maple_dynamics::DynamicsError>(())
//! ```
#![deny(missing_docs)]

mod config;
mod data;
mod ensemble;
mod error;
mod fit;
mod io;
mod net;
mod report;
mod resume;
mod state;
mod trainer;

pub use config::{DynamicsConfig, default_elites};
pub use data::{Index, TrainingData};
pub use ensemble::{Ensemble, MemberSet, Penalty, Prediction, penalty_of};
pub use error::{DynamicsError, Result};
pub use fit::{EpochLog, FitObserver, FitStart, Silent, fit, fit_resumable};
pub use io::{
    CONFIG_FILE, DEFAULT_CHECKPOINT_EVERY, DYNAMICS_FORMAT_KEY, DYNAMICS_FORMAT_VERSION,
    ENSEMBLE_FILE, FIT_STATE_DIR, FitOutcome, REPORT_FILE, fingerprint, fit_or_load,
    fit_or_load_with,
};
pub use report::{FitReport, StopReason};
pub use trainer::EnsembleTrainer;

/// Internals exposed for this crate's integration tests and benchmarks only (the training
/// forward of one member, to check the inference path against). Not a stable API.
#[doc(hidden)]
pub mod testing {
    use crate::Ensemble;
    use crate::net::MemberWork;

    /// Runs member `e`'s *training* forward (the pass that keeps activations for backward) on
    /// standardised inputs `x` `[n, S+A]`; returns means `[n, 1+S]` and bounded log-variances.
    pub fn training_forward(ens: &Ensemble, e: usize, x: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let lay = &ens.net.layout;
        let o = lay.out_dim;
        let mut w = MemberWork::new(lay, n);
        w.x.copy_from_slice(&x[..n * lay.in_dim]);
        w.forward(lay, ens.net.member(e), &ens.net.max_logvar, &ens.net.min_logvar, n);
        let mut mean = vec![0.0; n * o];
        for (m, row) in mean.chunks_exact_mut(o).zip(w.head.chunks_exact(2 * o)) {
            m.copy_from_slice(&row[..o]);
        }
        (mean, w.logvar)
    }

    /// Every parameter of every member, flat (for bitwise comparisons).
    pub fn parameters(ens: &Ensemble) -> Vec<f32> {
        let mut v = ens.net.params.clone();
        v.extend_from_slice(&ens.net.max_logvar);
        v.extend_from_slice(&ens.net.min_logvar);
        v
    }

    /// An unfitted ensemble of `cfg`'s shape, initialised as the fit initialises it (stream 1
    /// of `cfg.seed`), with an identity scaler and the first `cfg.elites` members as elites:
    /// the shipped inference on realistic weights without a fit (benchmarks).
    pub fn initialised(
        cfg: &crate::DynamicsConfig,
        obs_dim: usize,
        act_dim: usize,
    ) -> crate::Result<Ensemble> {
        cfg.validate()?;
        let net = crate::net::Net::initialised(cfg, obs_dim, act_dim);
        let scaler = maple_data::Normalizer::identity(obs_dim + act_dim);
        let elites = (0..cfg.elites.min(cfg.members)).collect();
        Ok(Ensemble::from_parts(cfg.clone(), obs_dim, act_dim, net, scaler, elites))
    }

    /// Scales member `e`'s parameters by `factor` (to build ensembles with known disagreement).
    pub fn scale_member(ens: &mut Ensemble, e: usize, factor: f32) {
        let ml = ens.net.layout.member_len;
        ens.net.params[e * ml..(e + 1) * ml].iter_mut().for_each(|p| *p *= factor);
    }
}
