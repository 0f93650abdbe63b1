//! Times one policy step of `ContextSac::act_into` (sampled actions, as in model rollouts) at
//! MAPLE's reference sizes (Hopper dims, GRU 128, embedding 16, actor [256, 256]) on `ROWS`
//! random rows, and prints a bit-level checksum of the actions, log-probs and hidden states.
//!
//! `cargo run --release -p maple-agents --example policy_step_speed -- [ROWS] [THREADS] [REPS]`

use std::time::Instant;

use maple_agents::context_sac::{ContextSac, ContextSacConfig};
use maple_core::Rng;

fn checksum(xs: &[f32]) -> u64 {
    xs.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, x| {
        (h ^ x.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let n = args.first().copied().unwrap_or(50_000);
    let threads = maple_nn::parallel::set_threads(args.get(1).copied().unwrap_or(0));
    let reps = args.get(2).copied().unwrap_or(7);
    let (s, a, hd) = (11, 3, 128);
    let mut rng = Rng::new(0);
    let agent = ContextSac::new(ContextSacConfig::new(s, a), &mut rng).expect("agent");
    let mut draw = |len: usize, k: f32| (0..len).map(|_| k * rng.normal()).collect::<Vec<f32>>();
    let (obs, last, hidden) = (draw(n * s, 1.0), draw(n * a, 0.5), draw(n * hd, 0.3));
    let mut sc = agent.act_scratch(n);
    let (mut action, mut new_hidden) = (vec![0.0; n * a], vec![0.0; n * hd]);
    let mut times = Vec::new();
    let mut sum = 0u64;
    for _ in 0..reps {
        let mut noise = Rng::new(7);
        let t = Instant::now();
        agent.act_into(
            &obs,
            &last,
            &vec![0.0; n],
            &hidden,
            n,
            false,
            &mut noise,
            &mut sc,
            &mut action,
            &mut new_hidden,
        );
        times.push(t.elapsed().as_secs_f64());
        sum = checksum(&action)
            ^ checksum(sc.log_probs()).rotate_left(1)
            ^ checksum(&new_hidden).rotate_left(2);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "policy step, {n} rows, {threads} threads: median {:.1} ms (min {:.1}, max {:.1}) checksum {sum:016x}",
        times[times.len() / 2] * 1e3,
        times[0] * 1e3,
        times[times.len() - 1] * 1e3
    );
}
