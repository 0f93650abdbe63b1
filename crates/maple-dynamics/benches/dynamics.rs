//! Benchmarks of the dynamics ensemble at MAPLE's Hopper shapes (obs 11, act 3; 20 members of
//! 4 × 200 swish, batch 256), the same shapes as `bench/pytorch_reference.py`'s
//! `ensemble20_epoch` and `ensemble20_infer`:
//!
//! * `epoch`  — one real fitting epoch (`maple_dynamics::fit`, `max_epochs = 1`) on 200,000
//!   synthetic transitions: shuffles, 782 steps, holdout evaluation;
//! * `infer`  — one rollout step of inference: `Ensemble::predict_into`, 20 members × 50,000
//!   rows into preallocated buffers (standardisation and `s` added back included);
//! * `memory` — peak resident memory (`VmHWM`) of a 2,000,000-transition fit: data, split,
//!   scaler, bootstrap indices, buffers, then 20 steps. Run it alone: VmHWM is per process.
//!
//! `cargo bench -p maple-dynamics --bench dynamics -- [epoch] [infer] [memory] [--json]`
//! (no name = `epoch infer`). Figures and the side-by-side PyTorch ratios: docs/PERFORMANCE.md.

use std::time::Instant;

use maple_core::Rng;
use maple_data::Transitions;
use maple_dynamics::{DynamicsConfig, Ensemble, FitObserver, Prediction, TrainingData, fit};

fn hopper_like(n: usize, seed: u64) -> Transitions {
    let mut rng = Rng::new(seed);
    let (s, a) = (11, 3);
    let observations: Vec<f32> = (0..n * s).map(|_| rng.normal()).collect();
    let actions: Vec<f32> = (0..n * a).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
    let next_observations = observations
        .iter()
        .enumerate()
        .map(|(i, o)| 0.95 * o + 0.05 * actions[(i / s) * a] + 0.1 * rng.normal())
        .collect();
    Transitions {
        obs_dim: s,
        act_dim: a,
        rewards: (0..n).map(|i| observations[i * s] + 0.1 * rng.normal()).collect(),
        observations,
        actions,
        next_observations,
        terminals: vec![false; n],
        timeouts: vec![false; n],
        source_rows: (0..n).collect(),
    }
}

/// Stops a fit after `left` steps and records each step's wall time.
struct Steps {
    left: usize,
    last: Instant,
    times: Vec<f64>,
}

impl FitObserver for Steps {
    fn on_step(&mut self, _: usize, _: usize) -> bool {
        let now = Instant::now();
        self.times.push((now - self.last).as_secs_f64());
        self.last = now;
        self.left = self.left.saturating_sub(1);
        self.left > 0
    }
}

fn vm_hwm_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn epoch() -> (f64, f64, f64) {
    let t = hopper_like(201_000, 1);
    let data = TrainingData::from_transitions(&t, false).unwrap();
    // 201,000 rows − 1,000 holdout = 200,000 training rows = 782 steps of 256.
    let cfg = DynamicsConfig { max_epochs: Some(1), ..DynamicsConfig::default() };
    let mut obs = Steps { left: usize::MAX, last: Instant::now(), times: Vec::new() };
    let (_, report) = fit(&data, &cfg, &mut obs).unwrap();
    assert_eq!(report.steps, 782);
    let min_ms = obs.times[1..].iter().copied().fold(f64::INFINITY, f64::min) * 1e3;
    let step_ms = median(&mut obs.times[1..]) * 1e3;
    (report.epoch_secs[0], step_ms, min_ms)
}

fn official_ensemble() -> Ensemble {
    // Weights after a few steps on synthetic data: the cost of inference does not depend on
    // the values.
    let t = hopper_like(3000, 2);
    let data = TrainingData::from_transitions(&t, false).unwrap();
    let cfg = DynamicsConfig { max_epochs: Some(1), ..DynamicsConfig::default() };
    let mut obs = Steps { left: 3, last: Instant::now(), times: Vec::new() };
    fit(&data, &cfg, &mut obs).unwrap().0
}

fn infer(reps: usize) -> (f64, f64) {
    let model = official_ensemble();
    let n = 50_000;
    let t = hopper_like(n, 3);
    let mut pred = Prediction::with_capacity(20, n, 14, 12);
    model.predict_into(&t.observations, &t.actions, n, &mut pred).unwrap();
    let mut times: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            model.predict_into(&t.observations, &t.actions, n, &mut pred).unwrap();
            s.elapsed().as_secs_f64()
        })
        .collect();
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    (median(&mut times), min)
}

fn memory() -> f64 {
    let t = hopper_like(2_000_000, 4);
    let data = TrainingData::from_transitions(&t, false).unwrap();
    let cfg = DynamicsConfig { max_epochs: Some(1), ..DynamicsConfig::default() };
    let mut obs = Steps { left: 20, last: Instant::now(), times: Vec::new() };
    let (model, _) = fit(&data, &cfg, &mut obs).unwrap();
    // And one rollout step of 50,000 rows, as a training run would do next.
    let n = 50_000;
    let mut pred = Prediction::with_capacity(20, n, 14, 12);
    model.predict_into(&t.observations[..n * 11], &t.actions[..n * 3], n, &mut pred).unwrap();
    vm_hwm_mb().unwrap_or(f64::NAN)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let json = args.iter().any(|a| a == "--json");
    let mut names: Vec<&str> =
        args.iter().map(String::as_str).filter(|a| !a.starts_with("--")).collect();
    if names.is_empty() {
        names = vec!["epoch", "infer"];
    }
    let threads = rayon::current_num_threads();
    let mut out = serde_json::Map::new();
    out.insert("threads".into(), threads.into());
    for name in names {
        match name {
            "epoch" => {
                let (secs, step_ms, min_ms) = epoch();
                if !json {
                    println!(
                        "ensemble20_epoch: {secs:.2} s per epoch (median step {step_ms:.1} ms, min {min_ms:.1}), {threads} threads"
                    );
                }
                out.insert("ensemble20_epoch_s_per_epoch".into(), secs.into());
                out.insert("ensemble20_epoch_step_ms".into(), step_ms.into());
                out.insert("ensemble20_epoch_min_step_ms".into(), min_ms.into());
            }
            "infer" => {
                let (med, min) = infer(7);
                if !json {
                    println!(
                        "ensemble20_infer: {:.0} ms per step (min {:.0}), {threads} threads",
                        med * 1e3,
                        min * 1e3
                    );
                }
                out.insert("ensemble20_infer_ms".into(), (med * 1e3).into());
                out.insert("ensemble20_infer_min_ms".into(), (min * 1e3).into());
            }
            "memory" => {
                let mb = memory();
                if !json {
                    println!("fit_2m_peak_rss: {mb:.0} MB (VmHWM)");
                }
                out.insert("fit_2m_peak_rss_mb".into(), mb.into());
            }
            other => {
                eprintln!("unknown benchmark {other}; choose epoch, infer, memory");
                std::process::exit(2);
            }
        }
    }
    if json {
        println!("{}", serde_json::Value::Object(out));
    }
}
