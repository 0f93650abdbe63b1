//! `maple context runs/R`: Appendix F.5 on a trained MAPLE run (`maple_train::context`).
//!
//! 1. **model** — `--states` dataset states rolled out `--horizon` steps in each of `--members`
//!    ensemble members (fixed per trajectory); `y` per step and member (Fig. 12) and the
//!    separability of the members' contexts per step, with the step from which it stays ≥ 1
//!    ("separable after k steps");
//! 2. **deployment** — `--steps`-step episodes in the real task, nominal and under the official
//!    robustness perturbations of the task (or `--perturb` ones), `y` over time;
//! 3. **disturbance** — the nominal episode again with the policy GRU's state replaced at
//!    `--disturb` steps (zeros, or noise of the episode's hidden-state scale), the steps until
//!    `y` is back beside the undisturbed episode's (`context::recovery_steps`, held 5 steps).
//!
//! Writes `context.json` and `f5-model`, `f5-deployment`, `f5-disturbance` (`.png` and `.svg`)
//! into `--out` (default `runs/R/context/`).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use maple_core::Rng;
use maple_data::{NextObsView, ReadOptions, read_dataset};
use maple_dynamics::Ensemble;
use maple_train::context::{
    DisturbKind, Disturbance, ModelExperiment, ModelExperimentSettings, Statistic, Trace,
    deployment_trace, model_experiment, recovery_steps,
};
use maple_train::eval::{
    Agent, RunInfo, parse_perturbation, perturbation_label, reference_perturbations,
};
use maple_train::rollout::RolloutBounds;
use serde::Serialize;

use crate::plot::{Figure, GREY, LegendPos, LinePlot, Panel, RefLine, Series, Style, TAB10};

/// Steps of the undisturbed `y` before a disturbance that set the recovery tolerance.
const BAND_WINDOW: usize = 50;
/// Consecutive steps back beside the undisturbed `y` that count as recovered.
const BAND_HOLD: usize = 5;
/// Standard errors apart from which the members' mean curves count as apart.
const CURVES_APART_SE: f64 = 3.0;

/// Arguments of `maple context`.
#[derive(clap::Args, Clone, Debug)]
pub struct ContextArgs {
    /// A run directory of a context agent (`maple train --algo maple`, `varibad-maple` or
    /// `varibad`).
    pub run: PathBuf,
    /// Dataset states rolled out in each member. Appendix F.5: 10,000.
    #[arg(long, default_value_t = 10_000)]
    pub states: usize,
    /// Steps of each model rollout. Appendix F.5: 10.
    #[arg(long, default_value_t = 10)]
    pub horizon: usize,
    /// How many ensemble members (the first elites; then the others). Appendix F.5 shows 10.
    #[arg(long, default_value_t = 10)]
    pub members: usize,
    /// Steps of each deployment episode. Appendix F.5: 1000.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Perturbed dynamics of the deployment traces (repeatable, e.g. `gravity=1.5`); default:
    /// the official robustness set of the task (`maple eval --perturb reference`).
    #[arg(long)]
    pub perturb: Vec<String>,
    /// Steps at which the hidden state is replaced. Appendix F.5: 200, 400, 600.
    #[arg(long, value_delimiter = ',', default_values_t = vec![200, 400, 600])]
    pub disturb: Vec<usize>,
    /// The replacement: `zeros` or `random` (normal noise of the episode's hidden-state scale).
    #[arg(long, default_value = "zeros")]
    pub disturb_kind: String,
    /// The statistic y: `l1` (Σ|z_i|) or `mean-abs` (Σ|z_i| / Dim(Z), the appendix literally).
    #[arg(long, default_value = "l1")]
    pub statistic: String,
    /// Seed of the start states, rollouts and episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The ensemble (default: the run's `dynamics/ensemble.safetensors`).
    #[arg(long)]
    pub ensemble: Option<PathBuf>,
    /// Output folder (default: `runs/R/context`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// One disturbance's outcome.
#[derive(Clone, Debug, Serialize)]
struct Recovery {
    at: usize,
    /// Steps until `y` is back in its band (`None`: not within the episode or before the
    /// next disturbance).
    steps: Option<usize>,
}

/// What `context.json` holds.
#[derive(Serialize)]
struct Report<'a> {
    run: String,
    task: &'a str,
    statistic: &'a str,
    seed: u64,
    model: &'a ModelExperiment,
    separable_after: Option<usize>,
    curves_apart_se: f64,
    curves_apart_after: Option<usize>,
    deployment: &'a [Trace],
    disturbance: &'a Trace,
    disturb_kind: DisturbKind,
    band_window: usize,
    band_hold: usize,
    recovery: &'a [Recovery],
}

fn statistic_of(s: &str) -> Result<Statistic> {
    Ok(match s {
        "l1" => Statistic::L1,
        "mean-abs" => Statistic::MeanAbs,
        other => bail!("--statistic {other:?}: expected l1 or mean-abs"),
    })
}

/// Runs `maple context`.
pub fn run(a: &ContextArgs) -> Result<()> {
    let statistic = statistic_of(&a.statistic)?;
    let kind = match a.disturb_kind.as_str() {
        "zeros" => DisturbKind::Zeros,
        "random" => DisturbKind::Random,
        other => bail!("--disturb-kind {other:?}: expected zeros or random"),
    };
    let info = RunInfo::read(&a.run)?;
    let Agent::Context(agent) = info.load_agent()? else {
        bail!(
            "{} is a {} run: only MAPLE's policy has a context (train with --algo maple)",
            a.run.display(),
            info.algo.name()
        );
    };
    let ens_path = a
        .ensemble
        .clone()
        .unwrap_or_else(|| a.run.join("dynamics").join(maple_dynamics::ENSEMBLE_FILE));
    let (ensemble, _) = Ensemble::load(&ens_path).with_context(|| {
        format!("loading the ensemble {} (give --ensemble)", ens_path.display())
    })?;
    let data_path = PathBuf::from(&info.dataset);
    let data = read_dataset(&data_path, &ReadOptions::default())
        .with_context(|| format!("reading the run's dataset {}", data_path.display()))?;
    let t = data.transitions(NextObsView::QLearning)?;
    let rows = t.observations.len() / t.obs_dim.max(1);
    if rows == 0 {
        bail!("{} holds no transitions", data_path.display());
    }
    let rng = Rng::new(a.seed);
    let mut pick = rng.fork(1);
    let s = t.obs_dim;
    let mut starts = Vec::with_capacity(a.states * s);
    for _ in 0..a.states {
        let r = pick.below(rows);
        starts.extend_from_slice(&t.observations[r * s..(r + 1) * s]);
    }
    let mut members: Vec<usize> = ensemble.elites().to_vec();
    members.extend((0..ensemble.members()).filter(|m| !ensemble.elites().contains(m)));
    members.truncate(a.members);
    let settings = ModelExperimentSettings { horizon: a.horizon, members, statistic };
    let bounds = RolloutBounds::from_transitions(&t);
    let model =
        model_experiment(&agent, &ensemble, info.task, &starts, &bounds, &settings, &rng.fork(2))?;
    let separable_after = model.separable_after(1.0);
    let curves_apart_after = model.curves_apart_after(CURVES_APART_SE);

    let perturbations = if a.perturb.is_empty() {
        reference_perturbations(info.task)
    } else {
        a.perturb.iter().map(|p| parse_perturbation(p)).collect::<Result<_, _>>()?
    };
    let mut deployment = Vec::new();
    for p in std::iter::once(Default::default()).chain(perturbations) {
        let mut env = info.env.perturbed(p)?.capped(a.steps).build(1)?;
        let label = perturbation_label(&p);
        let none = Disturbance::default();
        deployment.push(deployment_trace(
            &agent,
            env.as_mut(),
            a.steps,
            &none,
            statistic,
            &label,
            &rng.fork(3),
        )?);
    }
    let disturb = Disturbance { at: a.disturb.clone(), kind };
    let mut env = info.env.capped(a.steps).build(1)?;
    let disturbed = deployment_trace(
        &agent,
        env.as_mut(),
        a.steps,
        &disturb,
        statistic,
        "disturbed",
        &rng.fork(3),
    )?;
    let at = &disturbed.disturbed_at;
    let recovery: Vec<Recovery> = at
        .iter()
        .enumerate()
        .map(|(i, &t)| Recovery {
            at: t,
            steps: recovery_steps(
                &disturbed.y,
                &deployment[0].y,
                t,
                BAND_WINDOW,
                BAND_HOLD,
                at.get(i + 1).copied(),
            ),
        })
        .collect();

    let out = a.out.clone().unwrap_or_else(|| a.run.join("context"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let report = Report {
        run: a.run.display().to_string(),
        task: info.task.name(),
        statistic: statistic.name(),
        seed: a.seed,
        model: &model,
        separable_after,
        curves_apart_se: CURVES_APART_SE,
        curves_apart_after,
        deployment: &deployment,
        disturbance: &disturbed,
        disturb_kind: kind,
        band_window: BAND_WINDOW,
        band_hold: BAND_HOLD,
        recovery: &recovery,
    };
    let json = serde_json::to_string_pretty(&report)?;
    maple_core::atomic_write(&out.join("context.json"), json.as_bytes())?;
    let y_label =
        format!("y = {}", if statistic == Statistic::L1 { "Σ|z_i|" } else { "Σ|z_i| / Dim(Z)" });
    model_figure(&model, &y_label, info.task.name()).save(&out.join("f5-model"))?;
    deployment_figure(&deployment, &y_label).save(&out.join("f5-deployment"))?;
    disturbance_figure(&deployment[0], &disturbed, &y_label).save(&out.join("f5-disturbance"))?;

    match separable_after {
        Some(k) => println!(
            "model: {} members × {} states, separability ≥ 1 from step {k} of {} (last {:.2})",
            model.curves.len(),
            model.states,
            model.horizon,
            model.separability.last().copied().unwrap_or(f64::NAN)
        ),
        None => println!(
            "model: {} members × {} states, separability below 1 at the last step ({:.2})",
            model.curves.len(),
            model.states,
            model.separability.last().copied().unwrap_or(f64::NAN)
        ),
    }
    for tr in &deployment {
        let (lo, hi) = range(&tr.y);
        println!(
            "deployment {}: {} steps, return {:.1}, y in [{lo:.3}, {hi:.3}]",
            tr.label,
            tr.y.len(),
            tr.rewards.iter().sum::<f64>()
        );
    }
    match curves_apart_after {
        Some(k) => println!(
            "model: the members' mean y curves are ≥ {CURVES_APART_SE} standard errors apart from step {k} (last {:.1})",
            model.mean_separation.last().copied().unwrap_or(f64::NAN)
        ),
        None => println!(
            "model: the members' mean y curves are within {CURVES_APART_SE} standard errors at the last step ({:.1})",
            model.mean_separation.last().copied().unwrap_or(f64::NAN)
        ),
    }
    for &t in a.disturb.iter().filter(|t| !disturbed.disturbed_at.contains(t)) {
        println!(
            "disturbance at {t}: not applied, the episode ended after {} steps",
            disturbed.y.len()
        );
    }
    for r in &recovery {
        match r.steps {
            Some(k) => println!(
                "disturbance at {}: y back beside the undisturbed episode after {k} steps",
                r.at
            ),
            None => println!("disturbance at {}: y not back beside the undisturbed episode", r.at),
        }
    }
    println!("  -> {}", out.display());
    Ok(())
}

fn range(v: &[f64]) -> (f64, f64) {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (lo, hi)
}

/// `(step, value)` of the finite values of `v`.
fn per_step(v: &[f64]) -> Vec<(f64, f64)> {
    v.iter().enumerate().filter(|(_, y)| y.is_finite()).map(|(k, &y)| (k as f64, y)).collect()
}

fn line_plot(title: &str, x_label: &str, y_label: &str, series: Vec<Series>) -> LinePlot {
    LinePlot {
        title: title.into(),
        x_label: x_label.into(),
        y_label: y_label.into(),
        series,
        ref_lines: vec![],
        y_range: None,
        legend: LegendPos::UpperRight,
        integer_x: true,
    }
}

/// Fig. 12: `y` per step per member (mean ± std over the states), and the separability.
fn model_figure(m: &ModelExperiment, y_label: &str, task: &str) -> Figure {
    let curves = m
        .curves
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let pts = per_step(&c.mean);
            // The band of the same (finite) steps as the points.
            let band = c
                .mean
                .iter()
                .zip(&c.std)
                .filter(|(y, _)| y.is_finite())
                .map(|(&y, &s)| (y - s, y + s))
                .collect();
            let mut s = Series::line(format!("member {}", c.member), pts, TAB10[i % TAB10.len()]);
            s.band = Some(band);
            s.markers = true;
            s
        })
        .collect();
    // One marked curve per step against a dashed threshold.
    let ratio_panel = |title: &str, y_label: &str, name: &str, v: &[f64], color, at: f64| {
        let series = Series { markers: true, ..Series::line(name, per_step(v), color) };
        let mut p = line_plot(title, "rollout step", y_label, vec![series]);
        p.ref_lines = vec![RefLine { name: format!("{at}"), y: at, color: GREY }];
        p
    };
    let sep_plot = ratio_panel(
        "separability of z: between- / within-member variance",
        "ratio",
        "separability",
        &m.separability,
        TAB10[0],
        1.0,
    );
    let apart_plot = ratio_panel(
        "spread of the members' mean y, in standard errors",
        "standard errors",
        "spread / s.e.",
        &m.mean_separation,
        TAB10[1],
        CURVES_APART_SE,
    );
    Figure {
        title: format!(
            "{task}: context in the learned models, each member fixed ({} states)",
            m.states
        ),
        panels: vec![
            Panel::Line(line_plot("y per member (mean ± std)", "rollout step", y_label, curves)),
            Panel::Line(sep_plot),
            Panel::Line(apart_plot),
        ],
        cols: 3,
        panel_size: (560, 400),
    }
}

/// `y` over the deployment episodes, nominal and perturbed.
fn deployment_figure(traces: &[Trace], y_label: &str) -> Figure {
    let series = traces
        .iter()
        .enumerate()
        .map(|(i, t)| Series::line(t.label.clone(), per_step(&t.y), TAB10[i % TAB10.len()]))
        .collect();
    Figure {
        title: "context in deployment".into(),
        panels: vec![Panel::Line(line_plot("y over the episode", "time step", y_label, series))],
        cols: 1,
        panel_size: (900, 400),
    }
}

/// The disturbed episode against the undisturbed one: `y` and reward over time.
fn disturbance_figure(clean: &Trace, disturbed: &Trace, y_label: &str) -> Figure {
    // The two episodes' curves of one quantity, with a dashed mark at each disturbance.
    let panel = |clean_v: &[f64], disturbed_v: &[f64]| {
        let (lo, hi) = range(&[clean_v, disturbed_v].concat());
        let mut v = vec![
            Series::line("undisturbed", per_step(clean_v), TAB10[0]),
            Series::line("hidden state replaced", per_step(disturbed_v), TAB10[3]),
        ];
        v.extend(disturbed.disturbed_at.iter().map(|&t| Series {
            name: String::new(),
            points: vec![(t as f64, lo), (t as f64, hi)],
            band: None,
            color: GREY,
            style: Style::Dashed,
            markers: false,
        }));
        v
    };
    let ys = panel(&clean.y, &disturbed.y);
    let rs = panel(&clean.rewards, &disturbed.rewards);
    Figure {
        title: format!("hidden-state disturbances at steps {:?}", disturbed.disturbed_at),
        panels: vec![
            Panel::Line(line_plot("context", "time step", y_label, ys)),
            Panel::Line(line_plot("reward", "time step", "reward per step", rs)),
        ],
        cols: 1,
        panel_size: (900, 340),
    }
}
