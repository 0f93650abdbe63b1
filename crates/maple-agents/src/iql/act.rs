//! Acting with an [`Iql`] policy, its value functions, and its ONNX export.

use maple_core::Rng;
use maple_nn::onnx::OnnxGraph;
use maple_nn::rows::concat_rows;

use super::{Iql, clamp_log_std};

impl Iql {
    /// Actions `[n, A]` for `obs[n, S]`: the Gaussian mean `clip(μ(s), −1, 1)` (`deterministic`;
    /// IQLo's evaluation, `temperature = 0`) or a sample `clip(μ(s) + σ·ε, −1, 1)`, `ε ~ N(0, I)`
    /// from `rng` (IQLo `Learner.sample_actions`). Allocates per call; meant for acting.
    pub fn act(&self, obs: &[f32], n: usize, deterministic: bool, rng: &mut Rng) -> Vec<f32> {
        let a = self.cfg.act_dim;
        let mut cache = self.actor_net.cache(n);
        let mut action = self.actor_net.forward(&self.actor.data, obs, n, &mut cache).to_vec();
        if !deterministic {
            let (mut log_std, mut pass) = (vec![0.0; a], vec![0.0; a]);
            let (lo, hi) = (self.cfg.log_std_min, self.cfg.log_std_max);
            clamp_log_std(self.actor.view(self.log_std), lo, hi, &mut log_std, &mut pass);
            let mut eps = vec![0.0; n * a];
            rng.fill_normal(&mut eps);
            for (k, x) in action.iter_mut().enumerate() {
                *x += log_std[k % a].exp() * eps[k];
            }
        }
        action.iter_mut().for_each(|x| *x = x.clamp(-1.0, 1.0));
        action
    }

    /// The deterministic action of [`Iql::act`] as an ONNX graph: input `observation
    /// [batch, S]`, output `action [batch, A]` = the actor MLP then `Tanh` (the mean is already
    /// inside (−1, 1), so the clip is the identity and is left out).
    pub fn onnx_policy(&self) -> OnnxGraph {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let mut g = OnnxGraph::new();
        let obs = g.input("observation", s, "s_t");
        let mean = self.actor_net.onnx(&mut g, &self.actor.data, &obs, "actor", 0..a);
        g.output(&mean, "action", a, "tanh(linear): the Gaussian mean, the deterministic a_t");
        g
    }

    /// `(Q1(s, a), Q2(s, a))` for `obs[n, S]`, `act[n, A]` (online critics).
    pub fn q_values(&self, obs: &[f32], act: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let (s, a) = (self.cfg.obs_dim, self.cfg.act_dim);
        let mut sa = vec![0.0; n * (s + a)];
        concat_rows(obs, s, act, a, n, &mut sa);
        let mut cache = self.critic_net.cache(n);
        let net = &self.critic_net;
        let q1 = net.forward(&self.critics[0].arena.data, &sa, n, &mut cache).to_vec();
        let q2 = net.forward(&self.critics[1].arena.data, &sa, n, &mut cache).to_vec();
        (q1, q2)
    }

    /// `V(s)` for `obs[n, S]`.
    pub fn values(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let mut cache = self.value_net.cache(n);
        self.value_net.forward(&self.value.data, obs, n, &mut cache).to_vec()
    }
}

impl crate::MemorylessPolicy for Iql {
    fn obs_dim(&self) -> usize {
        self.cfg.obs_dim
    }

    fn act_dim(&self) -> usize {
        self.cfg.act_dim
    }

    fn act(&self, obs: &[f32], n: usize, deterministic: bool, rng: &mut Rng) -> Vec<f32> {
        Iql::act(self, obs, n, deterministic, rng)
    }

    fn onnx_policy(&self) -> OnnxGraph {
        Iql::onnx_policy(self)
    }

    fn updates(&self) -> u64 {
        Iql::updates(self)
    }
}
