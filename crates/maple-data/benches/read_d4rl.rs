//! Reading a 1M-transition D4RL-layout file (hopper dims: obs 11, action 3), written by this
//! crate's writer into a temporary folder. Plain `std::time` timing, best of a few runs; the
//! target is < 2 s for the contiguous file. Run: `cargo bench -p maple-data`.
//! `MAPLE_BENCH_ROWS` overrides the row count.

use std::time::{Duration, Instant};

use maple_core::Rng;
use maple_data::{
    Columns, Dataset, NextObsView, Provenance, ReadOptions, SegmentOptions, WriteOptions,
    read_d4rl, segment, write_d4rl,
};

fn hopper_like(n: usize, seed: u64) -> Dataset {
    let (s, a) = (11, 3);
    let mut rng = Rng::new(seed);
    let mut obs = vec![0.0f32; n * s];
    rng.fill_normal(&mut obs);
    let mut next = vec![0.0f32; n * s];
    // Inside an episode next_obs[i] = obs[i + 1]; episodes of 1000 steps end in timeouts,
    // with a terminal every 337th row as well.
    let mut timeouts = vec![false; n];
    let mut terminals = vec![false; n];
    for i in 0..n {
        timeouts[i] = i % 1000 == 999;
        terminals[i] = i % 337 == 336;
        let src = if i + 1 < n && !timeouts[i] && !terminals[i] { i + 1 } else { i };
        next[i * s..(i + 1) * s].copy_from_slice(&obs[src * s..(src + 1) * s]);
    }
    let mut actions = vec![0.0f32; n * a];
    for x in &mut actions {
        *x = rng.uniform_range(-1.0, 1.0);
    }
    let rewards = (0..n).map(|_| rng.uniform_range(0.0, 4.0)).collect();
    let cols = Columns {
        obs_dim: s,
        act_dim: a,
        observations: obs,
        actions,
        rewards,
        terminals,
        timeouts,
        next_observations: Some(next),
        ..Columns::default()
    };
    match Dataset::from_columns(cols, Provenance::in_memory(Some("hopper-bench-v2".into()))) {
        Ok(d) => d,
        Err(e) => panic!("bench data: {e}"),
    }
}

fn best_of<T>(runs: usize, mut f: impl FnMut() -> T) -> (Duration, T) {
    let mut best = Duration::MAX;
    let mut last = None;
    for _ in 0..runs {
        let t = Instant::now();
        let out = f();
        best = best.min(t.elapsed());
        last = Some(out);
    }
    match last {
        Some(out) => (best, out),
        None => panic!("runs must be > 0"),
    }
}

fn main() {
    let n: usize =
        std::env::var("MAPLE_BENCH_ROWS").ok().and_then(|v| v.parse().ok()).unwrap_or(1_000_000);
    let dir = std::env::temp_dir().join(format!("maple-data-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = hopper_like(n, 7);
    println!("maple-data read benchmark: {n} transitions, obs 11, action 3");
    for (name, opts) in [
        ("contiguous", WriteOptions::default()),
        ("gzip-4+shuffle", WriteOptions { gzip: Some(4) }),
    ] {
        let path = dir.join(format!("hopper-bench-{name}.hdf5"));
        let t = Instant::now();
        if let Err(e) = write_d4rl(&path, &data, &opts) {
            panic!("write: {e}");
        }
        let write = t.elapsed();
        let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        let (read, ds) = best_of(3, || match read_d4rl(&path, &ReadOptions::default()) {
            Ok(d) => d,
            Err(e) => panic!("read: {e}"),
        });
        assert_eq!(ds.len(), n);
        assert_eq!(ds.observations(), data.observations());
        println!(
            "  {name:<15} file {:>6.1} MB  write {:>6.3} s  read (best of 3) {:>6.3} s  {}",
            bytes as f64 / 1e6,
            write.as_secs_f64(),
            read.as_secs_f64(),
            if read.as_secs_f64() < 2.0 { "(< 2 s target: ok)" } else { "(over the 2 s target)" }
        );
        if name == "contiguous" {
            let (view, t) = best_of(3, || match ds.transitions(NextObsView::QLearning) {
                Ok(t) => t,
                Err(e) => panic!("view: {e}"),
            });
            let (seg, traj) = best_of(3, || segment(t.clone(), SegmentOptions::reference()));
            println!(
                "  qlearning view {:.3} s ({} transitions), segmentation {:.3} s ({} trajectories)",
                view.as_secs_f64(),
                t.len(),
                seg.as_secs_f64(),
                traj.count()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
