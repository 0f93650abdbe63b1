//! `maple bench`: times the engine workloads (see `bench.rs`) and, with `--pytorch PYTHON`,
//! runs `bench/pytorch_reference.py` on the same workloads in the same session, interleaved
//! workload by workload, and prints both times and their ratio.

mod maple_epoch;
mod roofline;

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
    /// Run only these workloads (repeatable). Default: the four of docs/REFERENCES.md R8.
    /// Offline baselines at `sac_update`'s shapes: `iql_update`, `cql_update`, `combo_update`,
    /// `mobile_update` time one update each; `td3bc_update` times one policy_freq cycle, i.e.
    /// TWO updates (critics only, then critics + actor + targets).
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
    /// `maple_epoch` / `maple_updates`: timed updates (the epoch's 1,000 are extrapolated).
    #[arg(long, default_value_t = 50)]
    epoch_updates: usize,
    /// `maple_epoch` / `maple_updates`: untimed updates before them.
    #[arg(long, default_value_t = 3)]
    epoch_warmup: usize,
    /// `maple_epoch` / `maple_rollout`: rollout starts (the paper: 50,000).
    #[arg(long, default_value_t = 50_000)]
    rollout_rows: usize,
    /// `maple_*`: transitions of the synthetic Hopper dataset.
    #[arg(long, default_value_t = 200_000)]
    transitions: usize,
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

/// The MAPLE-epoch workload names (`maple_epoch` = all three phases).
const MAPLE_NAMES: [&str; 4] = ["maple_epoch", "maple_refresh", "maple_rollout", "maple_updates"];

/// Runs the PyTorch side of one MAPLE-epoch phase; returns its JSON object for that phase
/// (with `foreign_load_cores` added).
fn pytorch_phase(
    python: &PathBuf,
    script: &PathBuf,
    args: &BenchArgs,
    name: &str,
    threads: usize,
) -> Result<serde_json::Value> {
    let out = std::process::Command::new(python)
        .arg(script)
        .args(["--threads", &threads.to_string(), "--only", name, "--json"])
        .args(["--epoch-updates", &args.epoch_updates.to_string()])
        .args(["--epoch-warmup", &args.epoch_warmup.to_string()])
        .args(["--rollout-rows", &args.rollout_rows.to_string()])
        .args(["--transitions", &args.transitions.to_string()])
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
    let mut phase = v.get(name).cloned().with_context(|| format!("no {name} in {line}"))?;
    if let (Some(obj), Some(f)) = (phase.as_object_mut(), v.get("foreign_load_cores")) {
        obj.insert("foreign_load_cores".into(), f.get(name).cloned().unwrap_or_default());
    }
    Ok(phase)
}

/// The 1-minute load average (`/proc/loadavg`), for the record.
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg").ok()?.split_whitespace().next()?.parse().ok()
}

/// `maple bench --only maple_epoch` (or one phase): Rust phase, then the PyTorch phase.
fn run_maple(args: &BenchArgs, threads: usize, names: &[String]) -> Result<()> {
    let phases = selected_phases(names);
    let sizes = epoch_sizes(args);
    let load_before = load_average();
    let mut torch = serde_json::Map::new();
    let rust = maple_epoch::run(&sizes, &phases, |ph, _| {
        if let Some(py) = &args.pytorch {
            let v = pytorch_phase(py, &args.script, args, ph.name(), threads)?;
            torch.insert(ph.name().into(), v);
        }
        Ok(())
    })?;
    let load_after = load_average();
    if !rust.qf1_loss_mean.is_finite() {
        bail!("maple_updates produced a non-finite critic loss");
    }
    let mut table = phase_rows(&rust, &phases, &torch, args.rollout_rows);
    let full = phases.len() == 3;
    let torch_epoch = (full && args.pytorch.is_some()).then(|| torch_epoch_s(&torch));
    if full {
        table.push(("epoch = rollout + updates + refresh/4 (s)".into(), rust.epoch_s, torch_epoch));
    }
    table.push(("peak RSS (MB)".into(), rust.peak_rss_mb, torch_peak_rss(&torch)));
    let roof = full.then(|| roofline_rows(&rust, &sizes, threads));
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "threads": threads,
                "load_before": load_before,
                "load_after": load_after,
                "rust": rust,
                "pytorch": torch,
                "pytorch_epoch_s": torch_epoch,
                "roofline": roof,
            })
        );
        return Ok(());
    }
    print_phase_table(args, &sizes, threads, &table);
    if let Some(r) = &roof {
        print_roofline(r);
    }
    print_epoch_footer(&rust, (load_before, load_after), &torch);
    Ok(())
}

/// The PyTorch side's JSON objects, by MAPLE-epoch phase name.
type TorchPhases = serde_json::Map<String, serde_json::Value>;

/// One row of the MAPLE-epoch table: what, the Rust value, the PyTorch value if measured.
type PhaseRow = (String, f64, Option<f64>);

/// The epoch phases the requested names select (`maple_epoch`: all of them).
fn selected_phases(names: &[String]) -> Vec<maple_epoch::Phase> {
    maple_epoch::Phase::ALL
        .into_iter()
        .filter(|p| names.iter().any(|n| n == "maple_epoch" || n == p.name()))
        .collect()
}

/// The benchmark's sizes from the command line (at least one timed update; 1,000 per epoch).
fn epoch_sizes(args: &BenchArgs) -> maple_epoch::EpochSizes {
    maple_epoch::EpochSizes {
        transitions: args.transitions,
        rollout_rows: args.rollout_rows,
        timed_updates: args.epoch_updates.max(1),
        warmup_updates: args.epoch_warmup,
        updates_per_epoch: 1000,
    }
}

/// The number the PyTorch side reported for `phase` under `key`, if any.
fn torch_number(torch: &TorchPhases, phase: &str, key: &str) -> Option<f64> {
    torch.get(phase).and_then(|v| v.get(key)).and_then(|x| x.as_f64())
}

/// The table's rows of the phases that ran: refresh, rollout, updates.
fn phase_rows(
    rust: &maple_epoch::EpochTimes,
    phases: &[maple_epoch::Phase],
    torch: &TorchPhases,
    rows: usize,
) -> Vec<PhaseRow> {
    use maple_epoch::Phase;
    let mut table: Vec<PhaseRow> = Vec::new();
    if phases.contains(&Phase::Refresh) {
        table.push((
            "refresh, both extractors (s)".into(),
            rust.refresh_s,
            torch_number(torch, "maple_refresh", "refresh_s"),
        ));
    }
    if phases.contains(&Phase::Rollout) {
        push_rollout_rows(&mut table, rust, torch, rows);
    }
    if phases.contains(&Phase::Updates) {
        push_update_rows(&mut table, rust, torch);
    }
    table
}

/// The rollout phase's rows: the whole rollout, then its parts timed alone.
fn push_rollout_rows(
    table: &mut Vec<PhaseRow>,
    rust: &maple_epoch::EpochTimes,
    torch: &TorchPhases,
    rows: usize,
) {
    let py = |key: &str| torch_number(torch, "maple_rollout", key);
    table.push((format!("rollout {rows} x 10 (s)"), rust.rollout_s, py("rollout_s")));
    table.push(("  the same, all 20 members (s)".into(), rust.rollout_all_members_s, None));
    table.push(("  starts + push (s)".into(), rust.starts_s + rust.push_s, py("starts_push_s")));
    table.push(("  one policy step alone (s)".into(), rust.policy_step_s, py("policy_step_s")));
    table.push((
        "  one ensemble step alone (s)".into(),
        rust.ensemble_step_s,
        py("ensemble_step_s"),
    ));
    table.push(("  the same, elites only (s)".into(), rust.ensemble_elites_step_s, None));
}

/// The updates phase's rows: mean and median update, batch sampling, the extrapolated 1,000.
fn push_update_rows(
    table: &mut Vec<PhaseRow>,
    rust: &maple_epoch::EpochTimes,
    torch: &TorchPhases,
) {
    let py = |key: &str| torch_number(torch, "maple_updates", key);
    table.push(("update, mean (ms)".into(), rust.update_mean_ms, py("update_mean_ms")));
    table.push(("update, median (ms)".into(), rust.update_median_ms, py("update_median_ms")));
    table.push((
        "  of which batch sampling (ms)".into(),
        rust.sample_mean_ms,
        py("sample_mean_ms"),
    ));
    table.push(("1000 updates, extrapolated (s)".into(), rust.updates_s, py("updates_s")));
}

/// PyTorch's epoch seconds, summed like the Rust side's: rollout + starts and push + updates +
/// a quarter of the refresh (NaN where a part is missing).
fn torch_epoch_s(torch: &TorchPhases) -> f64 {
    let g = |p: &str, k: &str| torch_number(torch, p, k).unwrap_or(f64::NAN);
    g("maple_rollout", "rollout_s")
        + g("maple_rollout", "starts_push_s")
        + g("maple_updates", "updates_s")
        + g("maple_refresh", "refresh_s") / 4.0
}

/// The largest peak RSS the PyTorch phases reported, if any did.
fn torch_peak_rss(torch: &TorchPhases) -> Option<f64> {
    ["maple_refresh", "maple_rollout", "maple_updates"]
        .iter()
        .filter_map(|p| torch_number(torch, p, "peak_rss_mb"))
        .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))))
}

/// The phase table: a heading, then per row Rust, PyTorch and their ratio (or dashes).
fn print_phase_table(
    args: &BenchArgs,
    sizes: &maple_epoch::EpochSizes,
    threads: usize,
    table: &[PhaseRow],
) {
    println!(
        "MAPLE epoch ({} transitions, {} timed updates after {} warm-up, threads {threads})",
        args.transitions, sizes.timed_updates, sizes.warmup_updates
    );
    println!("{:<44} {:>12} {:>12} {:>8}", "phase", "rust", "pytorch", "ratio");
    for (what, r, t) in table {
        match t {
            Some(t) => println!("{what:<44} {r:>12.3} {t:>12.3} {:>7.2}x", r / t),
            None => println!("{what:<44} {r:>12.3} {:>12} {:>8}", "-", "-"),
        }
    }
}

/// The closing line: the rollout's valid fraction, the load average before and after, and
/// the other processes' load the PyTorch side saw per phase.
fn print_epoch_footer(
    rust: &maple_epoch::EpochTimes,
    (load_before, load_after): (Option<f64>, Option<f64>),
    torch: &TorchPhases,
) {
    let fl: Vec<String> = torch
        .iter()
        .map(|(k, v)| {
            format!("{k} {}", v.get("foreign_load_cores").unwrap_or(&serde_json::Value::Null))
        })
        .collect();
    println!(
        "rollout valid fraction {:.3}; load average {:?} -> {:?}; PyTorch other-process load (cores): {}",
        rust.rollout_valid_frac,
        load_before,
        load_after,
        if fl.is_empty() { "-".to_string() } else { fl.join(", ") }
    );
}

/// The roofline of a full `maple_epoch` run: the FMA ceiling at 1 and `threads` threads, the
/// engine's product rate at three of the epoch's shapes, and per phase its FLOPs (from the
/// network sizes, [`roofline::Dims`]), seconds, GFLOP/s and share of the `threads` ceiling.
fn roofline_rows(
    rust: &maple_epoch::EpochTimes,
    sizes: &maple_epoch::EpochSizes,
    threads: usize,
) -> serde_json::Value {
    let dims = bench_dims(rust);
    let peak1 = roofline::fma_peak_gflops(1, 0.5);
    let peak = roofline::fma_peak_gflops(threads, 0.5);
    let gemm = gemm_rates();
    let rows = phase_rates(rust, sizes, &dims, peak);
    let parts = update_part_rates(rust, &dims, peak);
    serde_json::json!({
        "threads": threads,
        "fma_peak_gflops_1_thread": peak1,
        "fma_peak_gflops": peak,
        "gemm": gemm,
        "phases": rows,
        "update_parts": parts,
        "update_valid_mean": rust.update_valid_mean,
        "update_entries": dims.batch * dims.horizon,
        "members_predicted": rust.members_predicted,
    })
}

/// The network sizes of the bench's run: the synthetic Hopper (obs 11, act 3), the paper's
/// agent and the default-sized ensemble.
fn bench_dims(rust: &maple_epoch::EpochTimes) -> roofline::Dims {
    let cfg = maple_train::config::RunConfig::paper();
    let dyn_cfg = maple_dynamics::DynamicsConfig::default();
    roofline::Dims {
        obs: 11,
        act: 3,
        rnn: cfg.context.rnn_hidden,
        embed: maple_agents::context_sac::ContextSacConfig::new(11, 3).embed_dim,
        mlp: cfg.sac.mlp_hidden[0],
        ens_hidden: dyn_cfg.hidden_units,
        ens_layers: dyn_cfg.hidden_layers,
        members_predicted: rust.members_predicted,
        batch: cfg.sac.batch_rows,
        horizon: cfg.model.horizon,
    }
}

/// The engine's measured product rate at four of the epoch's shapes.
fn gemm_rates() -> Vec<serde_json::Value> {
    use maple_nn::Trans;
    [
        ("ensemble layer, 128 rows (NT)", 128, 200, 200, Trans::N, Trans::T),
        ("MLP layer, 2560 rows (NT)", 2560, 256, 256, Trans::N, Trans::T),
        ("MLP weight gradient (TN)", 256, 2560, 256, Trans::T, Trans::N),
        ("GRU input gates, 2560 rows (NT)", 2560, 142, 384, Trans::N, Trans::T),
    ]
    .into_iter()
    .map(|(what, m, k, n, ta, tb)| {
        serde_json::json!({ "shape": what, "m": m, "k": k, "n": n,
            "gflops": roofline::gemm_gflops(m, k, n, ta, tb, 0.3) })
    })
    .collect()
}

/// A rate's share of the FMA ceiling, in percent (none without a ceiling).
fn peak_share(peak: Option<f64>, gflops: f64) -> Option<f64> {
    peak.map(|p| 100.0 * gflops / p)
}

/// Per phase (rollout, updates, a quarter of the refresh) and for the epoch: GFLOP, seconds,
/// GFLOP/s and share of the ceiling.
fn phase_rates(
    rust: &maple_epoch::EpochTimes,
    sizes: &maple_epoch::EpochSizes,
    dims: &roofline::Dims,
    peak: Option<f64>,
) -> Vec<serde_json::Value> {
    let row_steps = sizes.rollout_rows as f64 * dims.horizon as f64 * rust.rollout_valid_frac;
    let phases = [
        ("rollout", row_steps * dims.rollout_step_flops(), rust.rollout_s),
        (
            "updates",
            sizes.updates_per_epoch as f64 * dims.update_flops(rust.update_valid_mean),
            rust.updates_s,
        ),
        ("refresh / 4", dims.refresh_flops(sizes.transitions as f64) / 4.0, rust.refresh_s / 4.0),
    ];
    let total_flop: f64 = phases.iter().map(|p| p.1).sum();
    let total_s = rust.rollout_s + rust.updates_s + rust.refresh_s / 4.0;
    let mut rows: Vec<serde_json::Value> = phases
        .iter()
        .map(|&(what, flop, s)| {
            let g = flop / s / 1e9;
            serde_json::json!({ "phase": what, "gflop": flop / 1e9, "secs": s, "gflops": g,
                "peak_share_pct": peak_share(peak, g) })
        })
        .collect();
    let g = total_flop / total_s / 1e9;
    rows.push(serde_json::json!({ "phase": "epoch (products only)", "gflop": total_flop / 1e9,
        "secs": total_s, "gflops": g, "peak_share_pct": peak_share(peak, g) }));
    rows
}

/// The update's parts, per update (the timed updates' mean): what the FLOPs of each part run
/// at, and the element-wise rest (sampling the batch included) without FLOPs.
fn update_part_rates(
    rust: &maple_epoch::EpochTimes,
    dims: &roofline::Dims,
    peak: Option<f64>,
) -> Vec<serde_json::Value> {
    let prof = serde_json::to_value(rust.update_profile).unwrap_or_default();
    let timed = rust.update_profile.updates.max(1) as f64;
    let mut parts: Vec<serde_json::Value> = dims
        .update_parts(rust.update_valid_mean)
        .iter()
        .map(|&(what, flop)| {
            let s = prof[what].as_f64().unwrap_or(f64::NAN) / timed;
            let g = flop / s / 1e9;
            serde_json::json!({ "part": what, "mflop": flop / 1e6, "ms": s * 1e3, "gflops": g,
                "peak_share_pct": peak_share(peak, g) })
        })
        .collect();
    let timed_s: f64 = parts.iter().map(|p| p["ms"].as_f64().unwrap_or(0.0)).sum::<f64>()
        + 1e3 * (rust.update_profile.optimisers + rust.update_profile.vae) / timed;
    parts.push(serde_json::json!({ "part": "optimisers", "mflop": 0.0,
        "ms": 1e3 * rust.update_profile.optimisers / timed }));
    parts.push(serde_json::json!({ "part": "sampling + untimed", "mflop": 0.0,
        "ms": rust.update_mean_ms - timed_s }));
    parts
}

fn print_roofline(r: &serde_json::Value) {
    let f = |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN);
    println!(
        "roofline: FMA peak {:.1} GFLOP/s at 1 thread, {:.1} at {} threads (register-only loop)",
        f(r, "fma_peak_gflops_1_thread"),
        f(r, "fma_peak_gflops"),
        r["threads"]
    );
    for g in r["gemm"].as_array().into_iter().flatten() {
        println!(
            "  gemm {:<36} {:>4}x{:>4}x{:>4} {:>7.1} GFLOP/s",
            g["shape"].as_str().unwrap_or(""),
            g["m"],
            g["k"],
            g["n"],
            f(g, "gflops")
        );
    }
    println!("{:<24} {:>10} {:>10} {:>10} {:>8}", "phase", "GFLOP", "s", "GFLOP/s", "% peak");
    for p in r["phases"].as_array().into_iter().flatten() {
        println!(
            "{:<24} {:>10.1} {:>10.2} {:>10.1} {:>7.1}%",
            p["phase"].as_str().unwrap_or(""),
            f(p, "gflop"),
            f(p, "secs"),
            f(p, "gflops"),
            f(p, "peak_share_pct")
        );
    }
    println!("{:<28} {:>8} {:>8} {:>10} {:>8}", "update part", "MFLOP", "ms", "GFLOP/s", "% peak");
    for p in r["update_parts"].as_array().into_iter().flatten() {
        println!(
            "{:<28} {:>8.0} {:>8.2} {:>10.1} {:>7.1}%",
            p["part"].as_str().unwrap_or(""),
            f(p, "mflop"),
            f(p, "ms"),
            f(p, "gflops"),
            f(p, "peak_share_pct")
        );
    }
    println!(
        "  (products only, 2 FLOP per multiply-add; rollout over live row-steps with {} members \
         predicted, updates at {:.0} valid of {} entries)",
        r["members_predicted"],
        f(r, "update_valid_mean"),
        r["update_entries"]
    );
}

/// Runs the benchmark.
pub fn run(args: &BenchArgs, threads: usize) -> Result<()> {
    let names: Vec<String> = if args.only.is_empty() {
        bench::NAMES[..4].iter().map(|s| s.to_string()).collect()
    } else {
        args.only.clone()
    };
    let (maple, names): (Vec<String>, Vec<String>) =
        names.into_iter().partition(|n| MAPLE_NAMES.contains(&n.as_str()));
    if !maple.is_empty() {
        run_maple(args, threads, &maple)?;
        if names.is_empty() {
            return Ok(());
        }
    }
    let mut rows = Vec::new();
    for name in &names {
        let mut w = bench::make(name, 0).with_context(|| {
            format!("unknown workload {name}; known: {:?} and {MAPLE_NAMES:?}", bench::NAMES)
        })?;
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
