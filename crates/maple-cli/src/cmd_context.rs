//! `maple context runs/R`: Appendix F.5 on a trained MAPLE run (`maple_train::context`).
//!
//! 1. **model** — `--states` dataset states rolled out `--horizon` steps in each of `--members`
//!    ensemble members (fixed per trajectory), under the run's own termination rule; `y` per
//!    step and member (Fig. 12) and the separability of the members' contexts per step, with
//!    the step from which it stays ≥ 1 ("separable after k steps");
//! 2. **deployment** — `--steps`-step episodes in the real task, nominal and under the official
//!    robustness perturbations of the task (or `--perturb` ones), `y` over time (the per-step
//!    mean of `--episodes` episodes);
//! 3. **disturbance** — the nominal episodes again with the policy GRU's state replaced at
//!    `--disturb` steps (zeros, noise of the episode's hidden-state scale, or a constant), the
//!    steps until `y` is back beside the undisturbed episodes' (`context::recovery_steps`,
//!    held 5 steps).
//!
//! Two modes (`context::Mode`): the default (`fresh`) starts the model rollouts from a zero
//! context and samples acting and the models as training does, one episode per deployment
//! curve; `--reference` is the official code's `vis` analysis (deterministic acting, each
//! member's mean, rollouts from the dataset step's stored context, the state set to −4 after
//! the action of steps 200, 400, 600, 20 episodes per curve). The module docs of
//! `maple_train::context` give the reason the default stays.
//!
//! Writes `context.json` (with the mode) and `f5-model`, `f5-deployment`, `f5-disturbance`
//! (`.png` and `.svg`) into `--out` (default `runs/R/context/`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use maple_agents::context_sac::ContextSac;
use maple_core::Rng;
use maple_data::{NextObsView, ReadOptions, SegmentOptions, Transitions, read_dataset, segment};
use maple_dynamics::Ensemble;
use maple_env::termination::Variant;
use maple_train::context::{
    DisturbKind, Disturbance, MeanTrace, Mode, ModelExperiment, ModelExperimentSettings, Statistic,
    TraceSettings, dataset_starts, deployment_episodes, fresh_starts, mean_trace, model_experiment,
    recovery_steps,
};
use maple_train::eval::{Agent, parse_perturbation, perturbation_label, reference_perturbations};
use maple_train::rollout::{ModelSampling, RolloutBounds};
use maple_train::run::RunInfo;
use maple_train::run::dir::DYNAMICS_DIR;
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
    /// The official code's `vis` analysis instead of the default reading. The model rollouts
    /// act deterministically, step each member's mean prediction (no sampling noise) and
    /// start from the dataset step's stored GRU state and previous action (the policy GRU run
    /// along the real trajectory, as training stores it); each deployment curve is the
    /// per-step mean of 20 episodes (--episodes); a disturbance sets every hidden unit to −4
    /// and the previous action to 0 after the action of steps 200, 400, 600 (the defaults of
    /// --disturb and --disturb-kind become 201,401,601 and constant:-4). Both modes roll out
    /// under the run's own termination rule. The default stays the fresh reading (a zero
    /// context, acting and the models sampled as in training, one episode per curve): whatever
    /// separates the members' contexts is then gathered inside the rollout under training's
    /// noise, which is the appendix's claim; and the official `vis` cannot have made the
    /// appendix's numbers as it stands (its
    /// mean |z| of a tanh context is at most 1, the appendix reports 4.0–7.6; it feeds back
    /// the reward and S − 1 state deltas instead of the next state and never terminates).
    /// docs/ALGORITHM.md (F.5) gives each setting's source.
    #[arg(long)]
    pub reference: bool,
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
    /// Deployment episodes averaged per step in each curve (default 1; with --reference 20,
    /// the official loop's count).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Perturbed dynamics of the deployment traces (repeatable, e.g. `gravity=1.5`); default:
    /// the official robustness set of the task (`maple eval --perturb reference`).
    #[arg(long)]
    pub perturb: Vec<String>,
    /// Steps before whose action the hidden state is replaced (default 200,400,600, Appendix
    /// F.5; with --reference 201,401,601: the official loop replaces it once the action of 200,
    /// 400 and 600 is taken).
    #[arg(long, value_delimiter = ',')]
    pub disturb: Option<Vec<usize>>,
    /// The replacement: `zeros`, `random` (normal noise of the episode's hidden-state scale)
    /// or `constant:V` (every unit V; --reference: `constant:-4`, also zeroing the previous
    /// action). Default: zeros.
    #[arg(long)]
    pub disturb_kind: Option<String>,
    /// The statistic y: `l1` (Σ|z_i|) or `mean-abs` (Σ|z_i| / Dim(Z), the appendix literally
    /// and the official `vis` code; a factor Dim(Z) apart).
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
    mode: Mode,
    statistic: &'a str,
    seed: u64,
    /// The run's termination rule, used by the model rollouts.
    termination: Variant,
    model: &'a ModelExperiment,
    separable_after: Option<usize>,
    curves_apart_se: f64,
    curves_apart_after: Option<usize>,
    /// Episodes per deployment curve.
    episodes: usize,
    deployment: &'a [MeanTrace],
    disturbance: &'a MeanTrace,
    disturb_kind: DisturbKind,
    disturb_zero_last_action: bool,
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

fn disturb_kind_of(s: &str) -> Result<DisturbKind> {
    let constant = |v: &str| v.parse::<f32>().ok().filter(|v| v.is_finite());
    Ok(match s {
        "zeros" => DisturbKind::Zeros,
        "random" => DisturbKind::Random,
        other => match other.strip_prefix("constant:").and_then(constant) {
            Some(v) => DisturbKind::Constant(v),
            None => bail!("--disturb-kind {other:?}: expected zeros, random or constant:V"),
        },
    })
}

/// The mode's disturbance with the flags that override it.
fn disturbance_of(a: &ContextArgs, mode: Mode) -> Result<Disturbance> {
    let mut d = mode.disturbance();
    if let Some(at) = &a.disturb {
        d.at = at.clone();
    }
    if let Some(kind) = &a.disturb_kind {
        d.kind = disturb_kind_of(kind)?;
    }
    Ok(d)
}

/// The run's context agent (an error for the other algorithms).
fn context_agent(info: &RunInfo, run: &Path) -> Result<Box<ContextSac>> {
    let Agent::Context(agent) = info.load_agent()? else {
        bail!(
            "{} is a {} run: only MAPLE's policy has a context (train with --algo maple)",
            run.display(),
            info.algo.name()
        );
    };
    Ok(agent)
}

fn load_ensemble(a: &ContextArgs) -> Result<Ensemble> {
    let path = a
        .ensemble
        .clone()
        .unwrap_or_else(|| a.run.join(DYNAMICS_DIR).join(maple_dynamics::ENSEMBLE_FILE));
    let (ensemble, _) = Ensemble::load(&path)
        .with_context(|| format!("loading the ensemble {} (give --ensemble)", path.display()))?;
    Ok(ensemble)
}

/// The run's dataset as transitions (the view training reads).
fn read_transitions(info: &RunInfo) -> Result<Transitions> {
    let path = PathBuf::from(&info.dataset);
    let data = read_dataset(&path, &ReadOptions::default())
        .with_context(|| format!("reading the run's dataset {}", path.display()))?;
    let t = data.transitions(NextObsView::QLearning)?;
    if t.is_empty() {
        bail!("{} holds no transitions", path.display());
    }
    Ok(t)
}

/// The members in order: the elites first, then the others, `count` of them.
fn member_order(ensemble: &Ensemble, count: usize) -> Vec<usize> {
    let mut members: Vec<usize> = ensemble.elites().to_vec();
    members.extend((0..ensemble.members()).filter(|m| !ensemble.elites().contains(m)));
    members.truncate(count);
    members
}

/// The model experiment: `states` dataset steps drawn from `rng.fork(1)`, started from the
/// mode's context, rolled out with `rng.fork(2)`.
fn run_model(
    a: &ContextArgs,
    mode: Mode,
    info: &RunInfo,
    agent: &ContextSac,
    statistic: Statistic,
    rng: &Rng,
) -> Result<ModelExperiment> {
    let ensemble = load_ensemble(a)?;
    let termination = info.termination()?;
    let t = read_transitions(info)?;
    let bounds = RolloutBounds::from_transitions(&t);
    let mut pick = rng.fork(1);
    let rows = t.len();
    let steps: Vec<usize> = (0..a.states).map(|_| pick.below(rows)).collect();
    let starts = match mode {
        Mode::Fresh => fresh_starts(agent, &t, &steps)?,
        // The segmentation training's env pool is built from (`offline::load_trajectories`).
        Mode::Reference => dataset_starts(agent, &segment(t, SegmentOptions::reference()), &steps)?,
    };
    let members = member_order(&ensemble, a.members);
    let settings = ModelExperimentSettings::new(mode, a.horizon, members, statistic, termination);
    let fork = rng.fork(2);
    Ok(model_experiment(agent, &ensemble, info.task, &starts, &bounds, &settings, &fork)?)
}

/// The deployment curves (nominal first, then each perturbation) and the disturbed nominal
/// curve, each the mean of `episodes` episodes from `rng.fork(3)`.
fn run_deployment(
    a: &ContextArgs,
    info: &RunInfo,
    agent: &ContextSac,
    statistic: Statistic,
    disturb: &Disturbance,
    episodes: usize,
    rng: &Rng,
) -> Result<(Vec<MeanTrace>, MeanTrace)> {
    let perturbations = if a.perturb.is_empty() {
        reference_perturbations(info.task)
    } else {
        a.perturb.iter().map(|p| parse_perturbation(p)).collect::<Result<_, _>>()?
    };
    let fork = rng.fork(3);
    let curve = |env_cfg: &maple_train::env::EnvConfig, d: &Disturbance, label: &str| {
        let mut env = env_cfg.capped(a.steps).build(1)?;
        let settings = TraceSettings { steps: a.steps, disturb: d, statistic, label };
        let traces = deployment_episodes(agent, env.as_mut(), &settings, episodes, &fork)?;
        anyhow::Ok(mean_trace(&traces, label))
    };
    let none = Disturbance::default();
    let mut deployment = Vec::new();
    for p in std::iter::once(Default::default()).chain(perturbations) {
        deployment.push(curve(&info.env.perturbed(p)?, &none, &perturbation_label(&p))?);
    }
    let disturbed = curve(&info.env, disturb, "disturbed")?;
    Ok((deployment, disturbed))
}

/// Each applied disturbance's recovery against the undisturbed nominal curve.
fn recoveries(disturbed: &MeanTrace, clean: &MeanTrace) -> Vec<Recovery> {
    let at = &disturbed.disturbed_at;
    at.iter()
        .enumerate()
        .map(|(i, &t)| Recovery {
            at: t,
            steps: recovery_steps(
                &disturbed.y,
                &clean.y,
                t,
                BAND_WINDOW,
                BAND_HOLD,
                at.get(i + 1).copied(),
            ),
        })
        .collect()
}

/// The name `v` has in files.
fn variant_name(v: Variant) -> String {
    serde_json::to_value(v).ok().and_then(|j| j.as_str().map(String::from)).unwrap_or_default()
}

/// Runs `maple context`.
pub fn run(a: &ContextArgs) -> Result<()> {
    let mode = if a.reference { Mode::Reference } else { Mode::Fresh };
    let statistic = statistic_of(&a.statistic)?;
    let disturb = disturbance_of(a, mode)?;
    let episodes = a.episodes.unwrap_or(mode.episodes());
    let info = RunInfo::read(&a.run)?;
    let agent = context_agent(&info, &a.run)?;
    let rng = Rng::new(a.seed);
    let model = run_model(a, mode, &info, &agent, statistic, &rng)?;
    let (deployment, disturbed) =
        run_deployment(a, &info, &agent, statistic, &disturb, episodes, &rng)?;
    let recovery = recoveries(&disturbed, &deployment[0]);

    let out = a.out.clone().unwrap_or_else(|| a.run.join("context"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let report = Report {
        run: a.run.display().to_string(),
        task: info.task.name(),
        mode,
        statistic: statistic.name(),
        seed: a.seed,
        termination: model.termination,
        model: &model,
        separable_after: model.separable_after(1.0),
        curves_apart_se: CURVES_APART_SE,
        curves_apart_after: model.curves_apart_after(CURVES_APART_SE),
        episodes,
        deployment: &deployment,
        disturbance: &disturbed,
        disturb_kind: disturb.kind,
        disturb_zero_last_action: disturb.zero_last_action,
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
    print_summary(&report, &disturb.at);
    println!("  -> {}", out.display());
    Ok(())
}

/// The mode line, the model experiment's two verdicts and each curve and disturbance.
fn print_summary(r: &Report<'_>, asked: &[usize]) {
    let m = r.model;
    let acting = if m.deterministic { "deterministic" } else { "sampled" };
    let context = match r.mode {
        Mode::Fresh => "a zero context",
        Mode::Reference => "the dataset's stored context",
    };
    let model = match m.sampling {
        ModelSampling::Sample => "sampled",
        ModelSampling::Mean => "mean",
    };
    println!(
        "mode {}: {acting} acting, {model} model steps from {context}, the run's {} \
         termination; {} episode(s) per deployment curve",
        r.mode.name(),
        variant_name(r.termination),
        r.episodes
    );
    print_model(m, r.separable_after, r.curves_apart_after);
    for tr in r.deployment {
        print_curve("deployment", tr);
    }
    let d = r.disturbance;
    for &t in asked.iter().filter(|t| !d.disturbed_at.contains(t)) {
        let longest = d.lengths.iter().copied().max().unwrap_or(0);
        match d.episodes {
            1 => {
                println!("disturbance at {t}: not applied, the episode ended after {longest} steps")
            }
            n => println!(
                "disturbance at {t}: not applied, all {n} episodes ended before it (the longest \
                 after {longest} steps)"
            ),
        }
    }
    for rec in r.recovery {
        match rec.steps {
            Some(k) => println!(
                "disturbance at {}: y back beside the undisturbed episode after {k} steps",
                rec.at
            ),
            None => {
                println!("disturbance at {}: y not back beside the undisturbed episode", rec.at)
            }
        }
    }
}

fn print_model(m: &ModelExperiment, separable_after: Option<usize>, apart: Option<usize>) {
    let last = m.separability.last().copied().unwrap_or(f64::NAN);
    let (k, n) = (m.curves.len(), m.states);
    match separable_after {
        Some(s) => println!(
            "model: {k} members × {n} states, separability ≥ 1 from step {s} of {} (last {last:.2})",
            m.horizon
        ),
        None => println!(
            "model: {k} members × {n} states, separability below 1 at the last step ({last:.2})"
        ),
    }
    let last = m.mean_separation.last().copied().unwrap_or(f64::NAN);
    match apart {
        Some(s) => println!(
            "model: the members' mean y curves are ≥ {CURVES_APART_SE} standard errors apart from step {s} (last {last:.1})"
        ),
        None => println!(
            "model: the members' mean y curves are within {CURVES_APART_SE} standard errors at the last step ({last:.1})"
        ),
    }
}

fn print_curve(what: &str, tr: &MeanTrace) {
    let (lo, hi) = range(&tr.y);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    if tr.episodes == 1 {
        println!(
            "{what} {}: {} steps, return {:.1}, y in [{lo:.3}, {hi:.3}]",
            tr.label,
            tr.y.len(),
            tr.returns.first().copied().unwrap_or(0.0)
        );
    } else {
        let lengths: Vec<f64> = tr.lengths.iter().map(|&l| l as f64).collect();
        println!(
            "{what} {}: {} episodes, mean return {:.1}, mean length {:.0}, mean y in [{lo:.3}, {hi:.3}]",
            tr.label,
            tr.episodes,
            mean(&tr.returns),
            mean(&lengths)
        );
    }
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

/// " (mean of N episodes)" for a curve of several episodes.
fn mean_note(t: &MeanTrace) -> String {
    if t.episodes > 1 { format!(" (mean of {} episodes)", t.episodes) } else { String::new() }
}

/// `y` over the deployment episodes, nominal and perturbed.
fn deployment_figure(traces: &[MeanTrace], y_label: &str) -> Figure {
    let series = traces
        .iter()
        .enumerate()
        .map(|(i, t)| Series::line(t.label.clone(), per_step(&t.y), TAB10[i % TAB10.len()]))
        .collect();
    Figure {
        title: format!(
            "context in deployment{}",
            traces.first().map(mean_note).unwrap_or_default()
        ),
        panels: vec![Panel::Line(line_plot("y over the episode", "time step", y_label, series))],
        cols: 1,
        panel_size: (900, 400),
    }
}

/// The disturbed episode against the undisturbed one: `y` and reward over time.
fn disturbance_figure(clean: &MeanTrace, disturbed: &MeanTrace, y_label: &str) -> Figure {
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
        title: format!(
            "hidden-state disturbances at steps {:?}{}",
            disturbed.disturbed_at,
            mean_note(disturbed)
        ),
        panels: vec![
            Panel::Line(line_plot("context", "time step", y_label, ys)),
            Panel::Line(line_plot("reward", "time step", "reward per step", rs)),
        ],
        cols: 1,
        panel_size: (900, 340),
    }
}

#[cfg(test)]
mod tests;
