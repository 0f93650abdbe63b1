//! `maple treasure`: the paper's Appendix B end to end — PPO trains the adaptable (GRU) and the
//! conservative (MLP) policy on Treasure Explorer for every seed, then the run directory gets
//! Figures 3–5 (PNG + SVG), Theorem 1 per dynamics, `report.md` and `results.json`.

use crate::plot::{
    BarLegend, BarMember, BarPlot, Figure, Grid, LegendPos, LinePlot, PALETTE, Panel, RefLine,
    Series, Style,
};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use maple_env::treasure::{Dynamics, DynamicsDraw};
use maple_train::treasure::{self, TreasureResults, TreasureRunConfig};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `maple treasure`.
#[derive(clap::Args, Debug, Clone)]
pub struct TreasureArgs {
    /// Number of seeds (0, 1, …, N−1), each training both policies.
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// Reward for hitting the ghost (App. B.1 uses −1, the optimal-policy paragraph −10).
    #[arg(long, default_value_t = -1.0, allow_hyphen_values = true)]
    pub ghost: f64,
    /// Output directory.
    #[arg(long, default_value = "runs/treasure")]
    pub out: PathBuf,
    /// PPO iterations per policy and seed (default: the config's, 300).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Base seed; sweep seed s uses stream s of it.
    #[arg(long, default_value_t = 0)]
    pub base_seed: u64,
    /// App. B.3: train the adaptable policy with the treasure dynamics this often (percent;
    /// ghost and nothing share the rest). Default: uniform over the three (App. B.2).
    #[arg(long)]
    pub treasure_percent: Option<u8>,
}

const ADAPT: plotters::style::RGBColor = PALETTE[0];
const CONS: plotters::style::RGBColor = PALETTE[1];
const OPT: plotters::style::RGBColor = PALETTE[2];
const PROBE: plotters::style::RGBColor = PALETTE[3];

/// Runs the experiment and writes everything into `args.out`.
pub fn run(args: &TreasureArgs) -> Result<()> {
    let cfg = run_config(args)?;
    anyhow::ensure!(args.seeds >= 1, "--seeds must be at least 1");
    let seeds: Vec<u64> = (0..args.seeds).collect();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating output directory {}", args.out.display()))?;
    let threads = rayon::current_num_threads();
    eprintln!(
        "maple treasure: {} seeds × 2 policies × {} PPO iterations ({} episodes each), ghost {}, {} threads",
        seeds.len(),
        cfg.iterations,
        cfg.episodes_per_iter,
        cfg.env.ghost_reward,
        threads
    );
    let (res, wall) = train_with_progress(&cfg, &seeds)?;
    eprintln!("trained in {wall:.1} s; writing {}", args.out.display());
    write_outputs(&res, &args.out, wall, threads)?;
    println!("{}", summary_lines(&res));
    println!(
        "wrote {}/{{report.md, results.json, fig3_learning_curves, fig4_cumulative_reward, fig5_trajectories, fig_theorem1}}",
        args.out.display()
    );
    Ok(())
}

/// The run's configuration: the defaults with the command line's overrides, validated.
fn run_config(args: &TreasureArgs) -> Result<TreasureRunConfig> {
    let mut cfg = TreasureRunConfig::default();
    cfg.env.ghost_reward = args.ghost;
    cfg.seed = args.base_seed;
    if let Some(it) = args.iterations {
        cfg.iterations = it;
    }
    if let Some(percent) = args.treasure_percent {
        cfg.adaptable_draw = DynamicsDraw::TreasureFavoured { percent };
    }
    cfg.validate().context("invalid treasure configuration")?;
    Ok(cfg)
}

/// Trains both policies for every seed behind a progress bar; the results and the wall seconds.
fn train_with_progress(cfg: &TreasureRunConfig, seeds: &[u64]) -> Result<(TreasureResults, f64)> {
    let total = seeds.len() as u64 * 2 * cfg.iterations as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} training [{elapsed_precise}] {wide_bar} {pos}/{len} iterations ({per_sec}, ETA {eta})",
        )
        .context("progress template")?,
    );
    let t0 = Instant::now();
    let res = treasure::run(cfg, seeds, &|| bar.inc(1)).context("training failed")?;
    bar.finish_and_clear();
    let wall = t0.elapsed().as_secs_f64();
    Ok((res, wall))
}

/// The run directory's files: the four figures, `results.json` and `report.md`.
fn write_outputs(res: &TreasureResults, out: &Path, wall: f64, threads: usize) -> Result<()> {
    fig3(res, &out.join("fig3_learning_curves"))?;
    fig4(res, &out.join("fig4_cumulative_reward"))?;
    fig5(res, &out.join("fig5_trajectories"))?;
    fig_theorem1(res, &out.join("fig_theorem1"))?;
    let json = serde_json::json!({
        "maple_version": env!("CARGO_PKG_VERSION"),
        "threads": threads,
        "train_wall_seconds": wall,
        "results": res,
    });
    maple_core::atomic_write(
        &out.join("results.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    let report = report_md(res, wall, threads);
    maple_core::atomic_write(&out.join("report.md"), report.as_bytes())?;
    Ok(())
}

use maple_core::stats::mean_se;

fn band_series(
    name: &str,
    color: plotters::style::RGBColor,
    xs: &[f64],
    runs: &[Vec<f64>],
) -> Series {
    let stats: Vec<(f64, f64)> =
        (0..xs.len()).map(|i| mean_se(&runs.iter().map(|r| r[i]).collect::<Vec<_>>())).collect();
    let mut s =
        Series::line(name, xs.iter().zip(&stats).map(|(&x, &(m, _))| (x, m)).collect(), color);
    s.band = Some(stats.iter().map(|&(m, se)| (m - se, m + se)).collect());
    s
}

fn fig3(res: &TreasureResults, stem: &Path) -> Result<()> {
    let xs: Vec<f64> =
        res.per_seed[0].adaptable.curve.iter().map(|c| c.env_steps as f64 / 1000.0).collect();
    let runs = |f: &dyn Fn(&treasure::SeedResult) -> &treasure::PolicyEval| -> Vec<Vec<f64>> {
        res.per_seed
            .iter()
            .map(|s| f(s).curve.iter().map(|c| c.expected_return).collect())
            .collect()
    };
    let n = res.seeds.len();
    let plot = LinePlot {
        title: format!(
            "Learning curves (mean ± s.e. over {n} seeds; ghost = {})",
            res.config.env.ghost_reward
        ),
        x_label: "environment steps (thousands)".into(),
        y_label: "expected return (uniform over dynamics)".into(),
        series: vec![
            band_series("adaptable (GRU + MLP)", ADAPT, &xs, &runs(&|s| &s.adaptable)),
            band_series("conservative (MLP)", CONS, &xs, &runs(&|s| &s.conservative)),
        ],
        ref_lines: vec![
            RefLine {
                name: format!("optimal ({:.0})", res.references.optimal.mean),
                y: res.references.optimal.mean,
                color: OPT,
            },
            RefLine {
                name: format!("probe-reduce ({:.0})", res.references.probe_reduce.mean),
                y: res.references.probe_reduce.mean,
                color: PROBE,
            },
        ],
        y_range: None,
        legend: LegendPos::MiddleRight,
        integer_x: false,
    };
    Figure {
        title: String::new(),
        panels: vec![Panel::Line(plot)],
        cols: 1,
        panel_size: (900, 560),
    }
    .save(stem)
}

fn fig4(res: &TreasureResults, stem: &Path) -> Result<()> {
    let h = res.config.env.horizon;
    let xs: Vec<f64> = (1..=h).map(|i| i as f64).collect();
    let panels = Dynamics::ALL
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let cum =
                |f: &dyn Fn(&treasure::SeedResult) -> &treasure::PolicyEval| -> Vec<Vec<f64>> {
                    res.per_seed.iter().map(|s| f(s).greedy[i].cumulative.clone()).collect()
                };
            let reference = |name: &str, acts: &str, color| {
                let moves: Vec<_> = acts
                    .chars()
                    .map(|c| {
                        if c == 'U' {
                            maple_env::treasure::Move::Up
                        } else {
                            maple_env::treasure::Move::Right
                        }
                    })
                    .collect();
                let t = treasure::eval::Trajectory::of(&res.config.env, *d, &moves);
                let mut s =
                    Series::line(name, xs.iter().copied().zip(t.cumulative).collect(), color);
                s.style = Style::Dashed;
                s.markers = true;
                s
            };
            let mut a = band_series("adaptable", ADAPT, &xs, &cum(&|s| &s.adaptable));
            a.markers = true;
            let mut c = band_series("conservative", CONS, &xs, &cum(&|s| &s.conservative));
            c.markers = true;
            Panel::Line(LinePlot {
                title: format!("{} dynamics", d.name()),
                x_label: "step".into(),
                y_label: "up-to-now cumulative reward".into(),
                series: vec![
                    a,
                    c,
                    reference("probe-reduce", &res.references.probe_reduce.actions[i], PROBE),
                    reference("optimal", &res.references.optimal.actions[i], OPT),
                ],
                ref_lines: vec![],
                y_range: None,
                legend: LegendPos::UpperLeft,
                integer_x: true,
            })
        })
        .collect();
    Figure {
        title: "Up-to-now cumulative reward per step (greedy policies; learned: solid, mean ± s.e. over seeds; exact: dashed)".into(),
        panels,
        cols: 3,
        panel_size: (520, 420),
    }
    .save(stem)
}

/// The most common greedy action string of a learned policy in dynamics `i`, and its count.
fn modal(res: &TreasureResults, adaptable: bool, i: usize) -> (String, usize) {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for s in &res.per_seed {
        let p = if adaptable { &s.adaptable } else { &s.conservative };
        let a = &p.greedy[i].actions;
        match counts.iter_mut().find(|(k, _)| k == a) {
            Some(e) => e.1 += 1,
            None => counts.push((a.clone(), 1)),
        }
    }
    counts.sort_by_key(|c| std::cmp::Reverse(c.1));
    counts.into_iter().next().unwrap_or_default()
}

fn fig5(res: &TreasureResults, stem: &Path) -> Result<()> {
    let n = res.seeds.len();
    let h = res.config.env.horizon;
    let cell = |c: char| -> (String, plotters::style::RGBColor) {
        if c == 'U' { ("↑ up".into(), PALETTE[1]) } else { ("→ right".into(), PALETTE[0]) }
    };
    let panels = Dynamics::ALL
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let (ca, na) = modal(res, false, i);
            let (aa, nad) = modal(res, true, i);
            let rows = [
                (format!("conservative ({nc}/{n})", nc = na), ca),
                ("optimal".to_string(), res.references.optimal.actions[i].clone()),
                (format!("adaptable ({nad}/{n})"), aa),
                ("probe-reduce".to_string(), res.references.probe_reduce.actions[i].clone()),
            ];
            Panel::Grid(Grid {
                title: format!("{} dynamics", d.name()),
                rows: rows.iter().map(|r| r.0.clone()).collect(),
                cols: (1..=h).map(|t| t.to_string()).collect(),
                x_label: "step".into(),
                cells: rows.iter().map(|r| r.1.chars().map(cell).collect()).collect(),
            })
        })
        .collect();
    Figure {
        title: "Greedy trajectories: action per step (learned policies: most common over seeds, count in brackets)".into(),
        panels,
        cols: 3,
        panel_size: (560, 300),
    }
    .save(stem)
}

fn fig_theorem1(res: &TreasureResults, stem: &Path) -> Result<()> {
    let t = &res.summary.theorem1_mean;
    let plot = BarPlot {
        title: "Theorem 1 per dynamics (learned greedy policies, mean over seeds)".into(),
        x_label: String::new(),
        y_label: "return difference".into(),
        categories: t.iter().map(|t| t.dynamics.clone()).collect(),
        members: vec![
            BarMember::plain(
                "lhs: J(π_a) − J(π_c)",
                ADAPT,
                &t.iter().map(|t| t.lhs).collect::<Vec<_>>(),
            ),
            BarMember::plain(
                "rhs: Δ_c − Δ_p − γ^(N_m+1)·J_ρΔ(π*)",
                CONS,
                &t.iter().map(|t| t.rhs).collect::<Vec<_>>(),
            ),
            BarMember::plain("Δ_c", OPT, &t.iter().map(|t| t.delta_c).collect::<Vec<_>>()),
            BarMember::plain("Δ_p", PROBE, &t.iter().map(|t| t.delta_p).collect::<Vec<_>>()),
        ],
        marks: Vec::new(),
        legend: BarLegend::Inside(LegendPos::UpperLeft),
    };
    Figure {
        title: String::new(),
        panels: vec![Panel::Bars(plot)],
        cols: 1,
        panel_size: (900, 520),
    }
    .save(stem)
}

fn summary_lines(res: &TreasureResults) -> String {
    let s = &res.summary;
    format!(
        "adaptable greedy return {:.3} ± {:.3} (probe-reduce {}, gap {:.2}%), expected {:.3}; conservative {:.3}; \
         probe-reduce trajectories {}/{} seeds; conservative always right {}/{}; Theorem 1 holds: {:?}",
        s.adaptable_greedy_mean,
        s.adaptable_greedy_se,
        res.references.probe_reduce.mean,
        100.0 * s.relative_gap_to_probe_reduce,
        s.adaptable_expected_mean,
        s.conservative_greedy_mean,
        s.seeds_matching_probe_reduce,
        res.seeds.len(),
        s.seeds_conservative_always_right,
        res.seeds.len(),
        s.theorem1_holds_all_seeds
    )
}

/// `report.md`: header → returns → done-when checks → Theorem 1 → trajectories → figures and
/// configuration.
fn report_md(res: &TreasureResults, wall: f64, threads: usize) -> String {
    let mut o = String::new();
    report_header(&mut o, res, wall, threads);
    returns_section(&mut o, res);
    done_when_section(&mut o, res);
    theorem1_section(&mut o, res);
    trajectories_section(&mut o, res);
    figures_and_config(&mut o, res);
    o
}

/// The title and the run's one-paragraph summary (dynamics, seeds, budget, training time).
fn report_header(o: &mut String, res: &TreasureResults, wall: f64, threads: usize) {
    let c = &res.config;
    let _ = writeln!(o, "# Treasure Explorer (Appendix B)\n");
    let _ = writeln!(
        o,
        "Ghost reward {}, horizon {}, {} seeds ({:?}), {} PPO iterations × {} episodes per policy and seed; \
         training took {:.1} s on {} threads.\n",
        c.env.ghost_reward,
        c.env.horizon,
        res.seeds.len(),
        res.seeds,
        c.iterations,
        c.episodes_per_iter,
        wall,
        threads
    );
}

/// The returns table: the exact reference policies, then the learned greedy ones; the
/// Bayes-optimal return and the sampling policies' expected returns below it.
fn returns_section(o: &mut String, res: &TreasureResults) {
    let s = &res.summary;
    let r = &res.references;
    let n = res.seeds.len();
    let _ = writeln!(o, "## Returns (uniform over the three dynamics)\n");
    let _ =
        writeln!(o, "| policy | ghost | nothing | treasure | mean |\n|---|---:|---:|---:|---:|");
    for (name, p) in [
        ("optimal (exact)", &r.optimal),
        ("probe-reduce (exact)", &r.probe_reduce),
        ("always right (exact)", &r.conservative),
        ("always up (exact)", &r.always_up),
    ] {
        let _ = writeln!(
            o,
            "| {name} | {} | {} | {} | {:.3} |",
            p.by_dynamics[0], p.by_dynamics[1], p.by_dynamics[2], p.mean
        );
    }
    let ab = s.adaptable_by_dynamics;
    let cb = s.conservative_by_dynamics;
    let _ = writeln!(
        o,
        "| adaptable, greedy (mean of {n} seeds) | {:.3} | {:.3} | {:.3} | {:.3} ± {:.3} |",
        ab[0], ab[1], ab[2], s.adaptable_greedy_mean, s.adaptable_greedy_se
    );
    let _ = writeln!(
        o,
        "| conservative, greedy (mean of {n} seeds) | {:.3} | {:.3} | {:.3} | {:.3} |",
        cb[0], cb[1], cb[2], s.conservative_greedy_mean
    );
    let _ = writeln!(
        o,
        "\nBayes-optimal return under the uniform prior (exact): {:.3}.",
        r.bayes_optimal
    );
    let _ = writeln!(
        o,
        "Exact expected return of the *sampling* policies (mean over seeds): adaptable {:.3}, conservative {:.3}.\n",
        s.adaptable_expected_mean, s.conservative_expected_mean
    );
}

/// The done-when checks, each with its measured value and yes / **no**.
fn done_when_section(o: &mut String, res: &TreasureResults) {
    let s = &res.summary;
    let n = res.seeds.len();
    let _ = writeln!(o, "## Done-when checks\n");
    let ok = |b: bool| if b { "yes" } else { "**no**" };
    let _ = writeln!(
        o,
        "- adaptable mean return within 2% of probe-reduce: {:.2}% → {}",
        100.0 * s.relative_gap_to_probe_reduce,
        ok(s.relative_gap_to_probe_reduce <= 0.02)
    );
    let _ = writeln!(
        o,
        "- greedy trajectories equal probe-reduce in all three dynamics: {}/{} seeds → {}",
        s.seeds_matching_probe_reduce,
        n,
        ok(s.seeds_matching_probe_reduce * 10 >= 9 * n)
    );
    let _ = writeln!(
        o,
        "- conservative policy always goes right: {}/{} seeds → {}",
        s.seeds_conservative_always_right,
        n,
        ok(s.seeds_conservative_always_right == n)
    );
    let _ = writeln!(
        o,
        "- Theorem 1 holds in every dynamics for every seed: {:?} → {}\n",
        s.theorem1_holds_all_seeds,
        ok(s.theorem1_holds_all_seeds.iter().all(|&b| b))
    );
}

/// Theorem 1 per dynamics: the learned policies' table, then the exact reference pair's.
fn theorem1_section(o: &mut String, res: &TreasureResults) {
    let s = &res.summary;
    let _ = writeln!(o, "## Theorem 1: J(π_a) − J(π_c) ≥ Δ_c − Δ_p − γ^(N_m+1)·J_ρΔ(π*)\n");
    let _ = writeln!(
        o,
        "Learned policies (greedy, γ = 1), mean over seeds; N_m is the largest over seeds, slack the smallest.\n"
    );
    let _ = writeln!(
        o,
        "| dynamics | J(π_a) | J(π_c) | Δ_c | Δ_p | N_m | γ^(N_m+1)·J_ρΔ | lhs | rhs | min slack | holds (all seeds) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    for (i, t) in s.theorem1_mean.iter().enumerate() {
        let _ = writeln!(
            o,
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {} |",
            t.dynamics,
            t.j_adaptable,
            t.j_conservative,
            t.delta_c,
            t.delta_p,
            t.n_m_max,
            t.discounted_j_rho_delta,
            t.lhs,
            t.rhs,
            t.min_slack,
            s.theorem1_holds_all_seeds[i]
        );
    }
    let _ = writeln!(o, "\nExact probe-reduce (π_a) vs always-right (π_c):\n");
    let _ = writeln!(
        o,
        "| dynamics | J(π_a) | J(π_c) | Δ_c | Δ_p | N_m | γ^(N_m+1)·J_ρΔ | lhs | rhs | holds |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    for t in &s.theorem1_reference {
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            t.dynamics.name(),
            t.j_adaptable,
            t.j_conservative,
            t.delta_c,
            t.delta_p,
            t.n_m,
            t.discounted_j_rho_delta,
            t.lhs,
            t.rhs,
            t.holds
        );
    }
}

/// The greedy action strings per seed and whether the adaptable one is probe-reduce's.
fn trajectories_section(o: &mut String, res: &TreasureResults) {
    let r = &res.references;
    let _ = writeln!(o, "\n## Greedy trajectories per seed (ghost / nothing / treasure)\n");
    let _ = writeln!(o, "| seed | adaptable | conservative | = probe-reduce |\n|---:|---|---|---|");
    for sr in &res.per_seed {
        let j = |p: &treasure::PolicyEval| {
            p.greedy.iter().map(|g| g.actions.clone()).collect::<Vec<_>>().join(" / ")
        };
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} |",
            sr.seed,
            j(&sr.adaptable),
            j(&sr.conservative),
            sr.adaptable.matches_probe_reduce
        );
    }
    let _ = writeln!(
        o,
        "\nReference: probe-reduce {}, optimal {}.\n",
        r.probe_reduce.actions.join(" / "),
        r.optimal.actions.join(" / ")
    );
}

/// The figure links and the run's configuration as JSON.
fn figures_and_config(o: &mut String, res: &TreasureResults) {
    let _ = writeln!(
        o,
        "## Figures\n\n![Figure 3](fig3_learning_curves.png)\n\n![Figure 4](fig4_cumulative_reward.png)\n\n![Figure 5](fig5_trajectories.png)\n\n![Theorem 1](fig_theorem1.png)\n"
    );
    let _ = writeln!(
        o,
        "## Configuration\n\n```json\n{}\n```",
        serde_json::to_string_pretty(&res.config).unwrap_or_default()
    );
}

#[cfg(test)]
mod tests;
