//! `maple bench`: times the engine workloads (see `bench.rs`) and, with `--pytorch PYTHON`,
//! runs `bench/pytorch_reference.py` on the same workloads in the same session, interleaved
//! workload by workload, and prints both times and their ratio.

use crate::bench;
use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `maple bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Timed steps per workload (the median is reported).
    #[arg(long, default_value_t = 30)]
    steps: usize,
    /// Untimed warm-up steps per workload.
    #[arg(long, default_value_t = 5)]
    warmup: usize,
    /// Run only these workloads (repeatable). Default: the four of platform.md §3.
    #[arg(long)]
    only: Vec<String>,
    /// A Python interpreter with torch installed (e.g. bench/.venv/bin/python): also run
    /// bench/pytorch_reference.py with the same thread count and print ratios.
    #[arg(long)]
    pytorch: Option<PathBuf>,
    /// Path of the PyTorch reference script.
    #[arg(long, default_value = "bench/pytorch_reference.py")]
    script: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Median and minimum milliseconds per step.
fn time_workload(w: &mut dyn bench::Workload, warmup: usize, steps: usize) -> (f64, f64, f32) {
    let mut check = 0.0;
    for _ in 0..warmup {
        check = w.step();
    }
    let mut times: Vec<f64> = (0..steps.max(1))
        .map(|_| {
            let t = Instant::now();
            check = w.step();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(|a, b| a.total_cmp(b));
    (times[times.len() / 2], times[0], check)
}

fn pytorch_time(
    python: &PathBuf,
    script: &PathBuf,
    name: &str,
    threads: usize,
    warmup: usize,
    steps: usize,
) -> Result<f64> {
    let out = std::process::Command::new(python)
        .arg(script)
        .args([
            "--threads",
            &threads.to_string(),
            "--steps",
            &steps.to_string(),
            "--warmup",
            &warmup.to_string(),
        ])
        .args(["--only", name, "--json"])
        .output()
        .with_context(|| format!("running {} {}", python.display(), script.display()))?;
    if !out.status.success() {
        bail!("PyTorch reference failed on {name}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .context("no JSON line from the PyTorch script")?;
    let v: serde_json::Value =
        serde_json::from_str(line).context("parsing the PyTorch script's JSON")?;
    let ms = v
        .get(name)
        .and_then(|x| x.as_f64().or_else(|| x.get("median_ms").and_then(|m| m.as_f64())));
    ms.with_context(|| format!("no time for {name} in {line}"))
}

/// Runs the benchmark.
pub fn run(args: &BenchArgs, threads: usize) -> Result<()> {
    let names: Vec<String> = if args.only.is_empty() {
        bench::NAMES[..4].iter().map(|s| s.to_string()).collect()
    } else {
        args.only.clone()
    };
    let mut rows = Vec::new();
    for name in &names {
        let mut w = bench::make(name, 0)
            .with_context(|| format!("unknown workload {name}; known: {:?}", bench::NAMES))?;
        let (steps, warmup) = if name == "ensemble20_epoch" {
            (args.steps.min(3), 1)
        } else {
            (args.steps, args.warmup)
        };
        let (med, min, check) = time_workload(w.as_mut(), warmup, steps);
        if !check.is_finite() {
            bail!("workload {name} produced a non-finite value ({check})");
        }
        let torch = match &args.pytorch {
            Some(py) => Some(pytorch_time(py, &args.script, name, threads, warmup, steps)?),
            None => None,
        };
        if !args.json {
            match torch {
                Some(t) => println!(
                    "{name:<18} rust {med:>10.2} ms   pytorch {t:>10.2} ms   ratio {:.2}x",
                    med / t
                ),
                None => println!("{name:<18} rust {med:>10.2} ms (min {min:.2})"),
            }
        }
        rows.push(serde_json::json!({"name": name, "rust_ms": med, "rust_min_ms": min, "pytorch_ms": torch, "ratio": torch.map(|t| med / t)}));
    }
    if args.json {
        println!("{}", serde_json::json!({"threads": threads, "workloads": rows}));
    } else {
        println!("threads: {threads}");
    }
    Ok(())
}
