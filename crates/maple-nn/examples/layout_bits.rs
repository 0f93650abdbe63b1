//! Whether `x · Wᵀ` through `Trans::T` on `W [out, in]` and `x · Wt` through `Trans::N` on a
//! transposed copy `Wt [in, out]` give the same bits, and how fast each is, at MAPLE's shapes.
//!   cargo run --release -p maple-nn --example layout_bits
use maple_core::Rng;
use maple_nn::{Trans, matmul};
use std::time::Instant;

fn main() {
    let mut rng = Rng::new(0);
    for &(m, k, n) in &[
        (256usize, 200usize, 200usize),
        (2048, 200, 200),
        (2048, 23, 200),
        (2048, 200, 36),
        (256, 142, 384),
        (2560, 256, 256),
    ] {
        let x: Vec<f32> = (0..m * k).map(|_| rng.normal()).collect();
        let w: Vec<f32> = (0..n * k).map(|_| rng.normal()).collect();
        let mut wt = vec![0.0f32; k * n];
        for o in 0..n {
            for i in 0..k {
                wt[i * n + o] = w[o * k + i];
            }
        }
        let (mut c1, mut c2) = (vec![0.0f32; m * n], vec![0.0f32; m * n]);
        let reps = (2e9 / (2.0 * (m * k * n) as f64)).max(3.0) as usize;
        let t = Instant::now();
        for _ in 0..reps {
            matmul(&mut c1, &x, Trans::N, &w, Trans::T, m, k, n, false);
        }
        let nt = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps {
            matmul(&mut c2, &x, Trans::N, &wt, Trans::N, m, k, n, false);
        }
        let nn = t.elapsed().as_secs_f64() / reps as f64;
        let same = c1.iter().zip(&c2).all(|(a, b)| a.to_bits() == b.to_bits());
        let diff = c1.iter().zip(&c2).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        let gf = |s: f64| 2.0 * (m * k * n) as f64 / s / 1e9;
        println!(
            "{m}x{k}x{n}: NT {:.1} GFLOP/s, NN {:.1} GFLOP/s, bitwise equal {same} (max diff {diff:e})",
            gf(nt),
            gf(nn)
        );
    }
}
