//! Prints single-thread GFLOP/s of the engine's matmul at MAPLE's shapes.
use maple_nn::{Trans, matmul};
use std::time::Instant;

fn main() {
    for &(m, k, n, ta, tb) in &[
        (256usize, 200usize, 200usize, Trans::N, Trans::T),
        (256, 256, 256, Trans::N, Trans::T),
        (200, 256, 200, Trans::T, Trans::N),
        (256, 200, 200, Trans::N, Trans::N),
        (2560, 40, 384, Trans::N, Trans::T),
        (256, 128, 384, Trans::N, Trans::T),
        (1024, 200, 200, Trans::N, Trans::T),
    ] {
        let a = vec![0.5f32; m * k];
        let b = vec![0.25f32; k * n];
        let mut c = vec![0.0f32; m * n];
        let reps = (2e9 / (2.0 * (m * k * n) as f64)) as usize + 1;
        matmul(&mut c, &a, ta, &b, tb, m, k, n, false);
        let t = Instant::now();
        for _ in 0..reps {
            matmul(&mut c, &a, ta, &b, tb, m, k, n, true);
        }
        let s = t.elapsed().as_secs_f64();
        println!(
            "{m}x{k}x{n} {ta:?}{tb:?}: {:.1} GFLOP/s",
            2.0 * (m * k * n * reps) as f64 / s / 1e9
        );
    }
}
