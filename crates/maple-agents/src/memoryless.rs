//! [`MemorylessPolicy`]: what evaluation, ONNX export and the Python actor need of an agent
//! whose policy reads the current observation only (the SAC baselines, CQL, COMBO, MOBILE,
//! TD3+BC, IQL), so that one code path serves them all.

use maple_core::Rng;
use maple_nn::onnx::OnnxGraph;

/// A trained policy `a = π(s)` with no recurrent state.
pub trait MemorylessPolicy: std::fmt::Debug + Send + Sync {
    /// Observation dimension `S` (what the caller passes; any normalisation is the policy's).
    fn obs_dim(&self) -> usize;
    /// Action dimension `A` (actions in `[−1, 1]^A`).
    fn act_dim(&self) -> usize;
    /// Actions `[n, A]` for `obs[n, S]`: the policy's deterministic action (`deterministic`), or
    /// a sample from it drawn from `rng` (a deterministic actor returns its action either way).
    fn act(&self, obs: &[f32], n: usize, deterministic: bool, rng: &mut Rng) -> Vec<f32>;
    /// The deterministic action as an ONNX graph: input `observation [batch, S]`, output
    /// `action [batch, A]`.
    fn onnx_policy(&self) -> OnnxGraph;
    /// Updates the policy was trained for.
    fn updates(&self) -> u64;
}

impl MemorylessPolicy for crate::sac::Sac {
    fn obs_dim(&self) -> usize {
        self.config().obs_dim
    }

    fn act_dim(&self) -> usize {
        self.config().act_dim
    }

    fn act(&self, obs: &[f32], n: usize, deterministic: bool, rng: &mut Rng) -> Vec<f32> {
        crate::sac::Sac::act(self, obs, n, deterministic, rng).0
    }

    fn onnx_policy(&self) -> OnnxGraph {
        crate::sac::Sac::onnx_policy(self)
    }

    fn updates(&self) -> u64 {
        crate::sac::Sac::updates(self)
    }
}
