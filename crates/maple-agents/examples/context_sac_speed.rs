//! Times `ContextSac::update` at MAPLE's reference sizes (Hopper dims, GRU 128, embedding 16,
//! [256, 256], 256 windows × 10) on random windows (`s′_t = s_{t+1}` inside each valid prefix; prefix lengths uniform in
//! 1..=10 (VALID = 10: all valid)), and prints a
//! bit-level checksum of every parameter afterwards, so that a speed change can be checked to
//! leave the arithmetic bitwise unchanged.
//!
//! `cargo run --release -p maple-agents --example context_sac_speed -- [UPDATES] [THREADS] [VALID]`

use std::time::Instant;

use maple_agents::context_sac::{ContextSac, ContextSacConfig};
use maple_core::Rng;
use maple_data::{PoolDims, SequenceBatch};

/// Process CPU seconds (user + system) from `/proc/self/stat`, 10 ms resolution.
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn checksum(xs: &[f32]) -> u64 {
    xs.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, x| {
        (h ^ x.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let updates = args.first().copied().unwrap_or(30);
    let threads = args.get(1).copied().unwrap_or(0);
    let threads = maple_nn::parallel::set_threads(threads);
    let all_valid = args.get(2) == Some(&10);
    let (s, a, h, b) = (11, 3, 10, 256);
    let mut cfg = ContextSacConfig::new(s, a);
    cfg.q_target_bounds = Some((-500.0, 500.0));
    let mut rng = Rng::new(0);
    let mut agent = ContextSac::new(cfg, &mut rng).expect("agent");
    let dims = PoolDims { hidden: 128, ..PoolDims::new(s, a, h) };
    let mut batch = SequenceBatch::new(dims, b);
    let mut fill = |v: &mut Vec<f32>, k: f32| v.iter_mut().for_each(|x| *x = k * rng.normal());
    fill(&mut batch.observations, 1.0);
    fill(&mut batch.next_observations, 1.0);
    fill(&mut batch.actions, 0.5);
    fill(&mut batch.last_actions, 0.5);
    fill(&mut batch.rewards, 1.0);
    fill(&mut batch.policy_hidden, 0.3);
    fill(&mut batch.value_hidden, 0.3);
    for r in 0..b {
        let len = if all_valid { h } else { 1 + rng.below(h) };
        for t in 0..h {
            batch.valid[r * h + t] = if t < len { 1.0 } else { 0.0 };
        }
        if rng.uniform() < 0.2 {
            batch.terminals[r * h + len - 1] = 1.0;
        }
        // Windows as rollouts write them: s′_t = s_{t+1} inside the valid prefix.
        for t in 0..len - 1 {
            let (o, nx) = (r * h + t, r * h + t + 1);
            let next = batch.observations[nx * s..(nx + 1) * s].to_vec();
            batch.next_observations[o * s..(o + 1) * s].copy_from_slice(&next);
        }
    }
    let mut rng_u = Rng::new(5);
    for _ in 0..3 {
        agent.update(&batch, &mut rng_u).expect("update");
    }
    let (c0, t0) = (cpu_seconds(), Instant::now());
    let mut times = Vec::with_capacity(updates);
    let mut loss = 0.0;
    for _ in 0..updates {
        let t = Instant::now();
        loss += agent.update(&batch, &mut rng_u).expect("update").qf1_loss;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - c0;
    times.sort_by(f64::total_cmp);
    println!(
        "threads {threads}: {updates} updates, median {:.2} ms, min {:.2} ms, mean {:.2} ms, \
         CPU {:.2} ms/update; loss sum {loss}",
        times[times.len() / 2],
        times[0],
        wall * 1e3 / updates as f64,
        cpu * 1e3 / updates as f64
    );
    println!(
        "checksum policy {:016x} value {:016x} target {:016x} alpha {}",
        checksum(&agent.policy_params().data),
        checksum(&agent.value_params().data),
        checksum(&agent.target_params().data),
        agent.alpha()
    );
}
