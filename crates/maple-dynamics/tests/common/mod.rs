//! Synthetic data shared by the integration tests: a linear-Gaussian system with known truth.
#![allow(dead_code, clippy::needless_range_loop)]

use maple_core::Rng;
use maple_data::Transitions;
use maple_dynamics::DynamicsConfig;

/// `s′ = A s + B a + diag(σ_s) ε`, `r = c·s + σ_r ε`; `s ~ N(0, I)`, `a ~ U(−1, 1)`.
pub struct Linear {
    pub a: [[f32; 3]; 3],
    pub b: [[f32; 2]; 3],
    pub c: [f32; 3],
    pub sigma_s: [f32; 3],
    pub sigma_r: f32,
}

pub const SYS: Linear = Linear {
    a: [[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.1, 0.0, 0.7]],
    b: [[0.5, 0.0], [0.0, 0.5], [0.3, -0.3]],
    c: [1.0, -0.5, 0.25],
    sigma_s: [0.05, 0.1, 0.2],
    sigma_r: 0.1,
};

impl Linear {
    /// Noise-free next state and reward.
    pub fn mean(&self, s: &[f32], a: &[f32]) -> ([f32; 3], f32) {
        let mut n = [0.0; 3];
        for i in 0..3 {
            n[i] = (0..3).map(|j| self.a[i][j] * s[j]).sum::<f32>()
                + (0..2).map(|j| self.b[i][j] * a[j]).sum::<f32>();
        }
        (n, (0..3).map(|j| self.c[j] * s[j]).sum())
    }

    /// `n` transitions from `seed`.
    pub fn sample(&self, n: usize, seed: u64) -> Transitions {
        let mut rng = Rng::new(seed);
        let mut t = Transitions {
            obs_dim: 3,
            act_dim: 2,
            observations: Vec::new(),
            actions: Vec::new(),
            next_observations: Vec::new(),
            rewards: Vec::new(),
            terminals: vec![false; n],
            timeouts: vec![false; n],
            source_rows: (0..n).collect(),
        };
        for _ in 0..n {
            let s: Vec<f32> = (0..3).map(|_| rng.normal()).collect();
            let a: Vec<f32> = (0..2).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
            let (m, r) = self.mean(&s, &a);
            for i in 0..3 {
                t.next_observations.push(m[i] + self.sigma_s[i] * rng.normal());
            }
            t.rewards.push(r + self.sigma_r * rng.normal());
            t.observations.extend_from_slice(&s);
            t.actions.extend_from_slice(&a);
        }
        t
    }
}

/// A small, fast configuration for tests (official constants otherwise).
pub fn small_config(members: usize, elites: usize, max_epochs: usize) -> DynamicsConfig {
    DynamicsConfig {
        members,
        elites,
        hidden_units: 48,
        hidden_layers: 2,
        hidden_decay: vec![2.5e-5, 5e-5],
        batch_size: 128,
        max_epochs: Some(max_epochs),
        seed: 7,
        ..DynamicsConfig::default()
    }
}

pub fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("maple-dynamics-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}
