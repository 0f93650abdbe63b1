//! The roofline of a MAPLE epoch: the machine's arithmetic ceiling measured here (a
//! register-only fused-multiply-add loop on 1 and on `threads` threads), the engine's matrix
//! product rate at the epoch's shapes, and each phase's FLOPs from the network sizes, so that
//! `maple bench` prints every phase's GFLOP/s and its share of the ceiling.
//!
//! FLOPs are counted as multiply-adds × 2 of the products only (element-wise work is not
//! counted), over the entries the engine computes: the rollout's live `(row, step)` pairs, the
//! update's valid window entries for the per-entry networks and every window entry for the
//! GRUs (which run the padded windows whole).

use std::time::Instant;

use maple_nn::{Trans, matmul};

/// FMA accumulators per thread: enough independent chains to hide the FMA latency (4 cycles ×
/// 2 pipes on Zen 3 and recent Intel cores need 8).
const CHAINS: usize = 12;

/// `iters` rounds of `CHAINS` 8-lane FMAs on registers; returns a sum so nothing is elided.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma_kernel(iters: usize, seed: f32) -> f32 {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_fmadd_ps, _mm256_set1_ps, _mm256_storeu_ps,
    };
    let mut acc: [__m256; CHAINS] = [_mm256_set1_ps(seed); CHAINS];
    let (a, b) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    for _ in 0..iters {
        for x in &mut acc {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let mut sum = acc[0];
    for x in &acc[1..] {
        sum = _mm256_add_ps(sum, *x);
    }
    let mut out = [0.0f32; 8];
    // SAFETY: `out` holds 8 floats, what an unaligned 256-bit store writes.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), sum) };
    out.iter().sum()
}

/// GFLOP/s of the FMA loop on `threads` threads at once (each for about `secs` seconds), or
/// `None` where the CPU has no AVX2 + FMA.
pub fn fma_peak_gflops(threads: usize, secs: f64) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return None;
        }
        // SAFETY (both calls): the CPU supports AVX2 and FMA, checked just above.
        let calibrate = Instant::now();
        std::hint::black_box(unsafe { fma_kernel(1_000_000, 1.0) });
        let per_iter = calibrate.elapsed().as_secs_f64() / 1e6;
        let iters = ((secs / per_iter.max(1e-12)) as usize).max(1_000_000);
        let t = Instant::now();
        std::thread::scope(|s| {
            for k in 0..threads.max(1) {
                s.spawn(move || std::hint::black_box(unsafe { fma_kernel(iters, k as f32) }));
            }
        });
        let flops = (threads.max(1) * iters * CHAINS * 8 * 2) as f64;
        Some(flops / t.elapsed().as_secs_f64() / 1e9)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (threads, secs);
        None
    }
}

/// GFLOP/s of one engine matrix product `C[m, n] = A·B` (`A` `[m, k]` or its transpose, `B`
/// `[k, n]` or its transpose), repeated for about `secs` seconds, on the calling thread's pool.
pub fn gemm_gflops(m: usize, k: usize, n: usize, ta: Trans, tb: Trans, secs: f64) -> f64 {
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    matmul(&mut c, &a, ta, &b, tb, m, k, n, false);
    let flop = 2.0 * (m * k * n) as f64;
    let t = Instant::now();
    let mut reps = 0usize;
    while t.elapsed().as_secs_f64() < secs || reps == 0 {
        matmul(&mut c, &a, ta, &b, tb, m, k, n, true);
        reps += 1;
    }
    flop * reps as f64 / t.elapsed().as_secs_f64() / 1e9
}

/// The sizes the FLOP model needs (the `paper` preset's networks on Hopper's dimensions).
#[derive(Clone, Copy, Debug)]
pub struct Dims {
    /// Observation width S.
    pub obs: usize,
    /// Action width A.
    pub act: usize,
    /// GRU hidden width H.
    pub rnn: usize,
    /// Context embedding width E.
    pub embed: usize,
    /// MLP hidden width (two layers).
    pub mlp: usize,
    /// Ensemble hidden width and layer count.
    pub ens_hidden: usize,
    /// Hidden layers of an ensemble member.
    pub ens_layers: usize,
    /// Ensemble members predicted per rollout step.
    pub members_predicted: usize,
    /// Windows per update batch B.
    pub batch: usize,
    /// Window length T (the horizon).
    pub horizon: usize,
}

impl Dims {
    /// One GRU step on one row: `3H·(in + H)`, in = S + A.
    fn gru_step(&self) -> f64 {
        (3 * self.rnn * (self.obs + self.act + self.rnn)) as f64
    }
    /// An actor forward on one row: `[E + S] → mlp → mlp → 2A`.
    fn actor(&self) -> f64 {
        ((self.embed + self.obs) * self.mlp + self.mlp * self.mlp + self.mlp * 2 * self.act) as f64
    }
    /// A critic forward on one row: `[E + S + A] → mlp → mlp → 1`.
    fn critic(&self) -> f64 {
        ((self.embed + self.obs + self.act) * self.mlp + self.mlp * self.mlp + self.mlp) as f64
    }
    /// One ensemble member on one row: `[S + A] → h (× layers) → 2(1 + S)`.
    fn member(&self) -> f64 {
        let h = self.ens_hidden;
        ((self.obs + self.act) * h + (self.ens_layers - 1) * h * h + h * 2 * (1 + self.obs)) as f64
    }

    /// FLOPs of one rollout row-step: the policy's GRU step, embedding and actor, and the
    /// predicted members.
    pub fn rollout_step_flops(&self) -> f64 {
        let policy = self.gru_step() + (self.rnn * self.embed) as f64 + self.actor();
        2.0 * (policy + self.members_predicted as f64 * self.member())
    }

    /// FLOPs of one context-SAC update with `valid` valid entries of the `B·T` window entries:
    /// both GRUs forward over every entry and one extra step per row, both backward (weights
    /// and recurrent gradient, `3H·(in + H) + 3H·H` per entry); per valid entry both
    /// embeddings forward and backward, the next-state actor and both target critics, both
    /// critics forward and backward (weights and input), the actor forward and backward and
    /// both critics forward and input-backward on its actions.
    pub fn update_flops(&self, valid: f64) -> f64 {
        let n = (self.batch * self.horizon) as f64;
        let b = self.batch as f64;
        let g = self.gru_step();
        let g_back = g + (3 * self.rnn * self.rnn) as f64;
        let windowed = 2.0 * n * g + 2.0 * b * g + 2.0 * n * g_back;
        let (a, c) = (self.actor(), self.critic());
        let embed = 6.0 * (self.rnn * self.embed) as f64;
        let per_valid = embed + (a + 2.0 * c) + 6.0 * c + (3.0 * a + 4.0 * c);
        2.0 * (windowed + valid * per_valid)
    }

    /// [`Dims::update_flops`] split as `maple_agents::context_sac::UpdateProfile` times the
    /// update: `(part, FLOPs)` for the GRUs forward (with the embeddings forward), the current
    /// actor, the target, the critics, the value extractor's backward, the actor's backward
    /// (with the critics on its actions) and the policy extractor's backward. The parts sum to
    /// [`Dims::update_flops`].
    pub fn update_parts(&self, valid: f64) -> [(&'static str, f64); 7] {
        let n = (self.batch * self.horizon) as f64;
        let b = self.batch as f64;
        let g = self.gru_step();
        let g_back = g + (3 * self.rnn * self.rnn) as f64;
        let (a, c) = (self.actor(), self.critic());
        let e = (self.rnn * self.embed) as f64;
        [
            ("gru_forward", 2.0 * (2.0 * n * g + 2.0 * b * g + 4.0 * valid * e)),
            ("actor_forward", 2.0 * valid * a),
            ("target", 2.0 * valid * (a + 2.0 * c)),
            ("critics", 2.0 * valid * 6.0 * c),
            ("value_extractor_backward", 2.0 * (n * g_back + valid * e)),
            ("actor_backward", 2.0 * valid * (2.0 * a + 4.0 * c)),
            ("policy_extractor_backward", 2.0 * (n * g_back + valid * e)),
        ]
    }

    /// FLOPs of the hidden-state refresh over `steps` real steps: both GRUs, one step each.
    pub fn refresh_flops(&self, steps: f64) -> f64 {
        2.0 * 2.0 * steps * self.gru_step()
    }
}

#[cfg(test)]
mod tests;
