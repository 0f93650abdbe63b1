//! `maple-nn`: the purpose-built neural-network engine behind MAPLE.
//!
//! Written in the manner of llm.c: every layer type MAPLE needs has an explicit `forward` and
//! `backward` over flat `f32` buffers, and every parameter lives in a [`ParamArena`] — one
//! contiguous buffer of values and one of gradients per group of networks — so Adam, Polyak
//! averaging, clipping and checkpointing are single loops. Layers own no state beyond where
//! their parameters live; activations needed by backward live in caches allocated once and reused,
//! so steady-state training does not allocate.
//!
//! | piece | what |
//! |---|---|
//! | [`ParamArena`], [`Slot`] | flat parameters + gradients with named views |
//! | [`Linear`], [`Mlp`] | dense layers |
//! | [`Gru`] | PyTorch-formulation GRU, single step and masked sequences with full BPTT |
//! | [`Activation`] | relu, tanh, sigmoid, swish |
//! | [`TanhGaussian`], [`DiagGaussian`], [`Categorical`] | policy heads |
//! | [`loss`] | MSE (masked) |
//! | [`Adam`], [`AdamState`], [`polyak`], [`clip_grad_norm`] | optimisation; the full optimiser state for resume |
//! | [`Checkpoint`] | safetensors checkpoints, atomic writes |
//! | [`check_gradient`] | central finite differences |
//! | [`onnx`] | ONNX graphs of the layers ([`onnx::OnnxGraph`]) for exporting policies |
//!
//! Matrix products go through the `gemm` crate single-threaded; parallelism is coarse (members,
//! critics, row blocks) via rayon, and each unit of work is computed identically whatever the
//! thread count, so results are bitwise reproducible for a seed.
//!
//! ```
//! use maple_core::Rng;
//! use maple_nn::{Activation, Adam, AdamConfig, Init, Mlp, ParamArena, loss};
//!
//! // Fit y = 2x − 1 with a tiny MLP.
//! let mut arena = ParamArena::new();
//! let net = Mlp::new(&mut arena, "f", 1, &[16, 1], Activation::Tanh, Activation::Identity);
//! let mut rng = Rng::new(0);
//! net.init(&mut arena.data, Init::TorchLinear, &mut rng);
//! let mut cache = net.cache(32);
//! let mut opt = Adam::new(AdamConfig::torch_adam(1e-2), arena.len());
//! let x: Vec<f32> = (0..32).map(|i| i as f32 / 16.0 - 1.0).collect();
//! let y: Vec<f32> = x.iter().map(|x| 2.0 * x - 1.0).collect();
//! let mut dy = vec![0.0; 32];
//! let mut last = f32::INFINITY;
//! for _ in 0..500 {
//!     arena.zero_grad();
//!     let out = net.forward(&arena.data, &x, 32, &mut cache);
//!     last = loss::mse(out, &y, None, &mut dy);
//!     let (p, g) = arena.split();
//!     net.backward(p, g, &x, &dy, &mut cache, None);
//!     let ParamArena { data, grad, .. } = &mut arena;
//!     opt.step(data, grad);
//! }
//! assert!(last < 1e-3, "{last}");
//! ```
#![deny(missing_docs)]

mod activation;
mod arena;
mod checkpoint;
mod error;
pub mod fastmath;
mod fdcheck;
mod gru;
mod heads;
mod init;
mod linear;
pub mod loss;
mod matmul;
mod mlp;
pub mod onnx;
mod optim;
pub mod parallel;
pub mod rows;

pub use activation::{Activation, sigmoid, softplus};
pub use arena::{Entry, ParamArena, Slot, two_mut};
pub use checkpoint::{Checkpoint, FORMAT_KEY, FORMAT_VERSION};
pub use error::NnError;
pub use fdcheck::{GradCheck, check_gradient};
pub use gru::{Gru, GruCache};
pub use heads::{
    Categorical, DiagGaussian, GaussianCache, GaussianHeadConfig, HALF_LN_2PI, TanhGaussian,
    log_one_minus_tanh_sq,
};
pub use init::Init;
pub use linear::Linear;
pub use matmul::{Trans, inside_gemm, matmul, matmul_reference};
pub use mlp::{Mlp, MlpCache};
pub use optim::{Adam, AdamConfig, AdamState, clip_grad_norm, grad_norm, polyak};
