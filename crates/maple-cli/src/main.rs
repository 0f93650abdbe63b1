//! The `maple` command-line tool: offline model-based RL (MAPLE) in Rust.
//!
//! Errors are printed with the causes that add information ([`errors::render`]) and the
//! process exits with status 2.

mod bench;
mod cmd_bench;
mod cmd_collect;
mod cmd_context;
mod cmd_dynamics;
mod cmd_eval;
mod cmd_export;
mod cmd_inspect;
mod cmd_quickstart;
mod cmd_report;
mod cmd_train;
mod cmd_treasure;
mod errors;
mod plot;
mod signals;
mod sweep;

use clap::{Parser, Subcommand};

/// MAPLE: offline model-based adaptable policy learning.
#[derive(Parser, Debug)]
#[command(name = "maple", version, about, long_about = None)]
struct Cli {
    /// Worker threads for the engine (0 = all available cores).
    #[arg(long, global = true, default_value_t = 0)]
    threads: usize,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Appendix F.5 on a MAPLE run: the context per member in the learned models, in deployment, under hidden-state disturbances.
    Context(cmd_context::ContextArgs),
    /// Engine micro-benchmarks at MAPLE's shapes, optionally side by side with PyTorch.
    Bench(cmd_bench::BenchArgs),
    /// Behaviour datasets for Hopper / HalfCheetah / Walker2d by D4RL's protocol (random, medium, expert, medium-replay, medium-expert), training SAC online when needed.
    Collect(cmd_collect::CollectArgs),
    /// The probabilistic dynamics ensemble: `maple dynamics fit --dataset D --out runs/R`.
    Dynamics(cmd_dynamics::DynamicsArgs),
    /// Evaluate a trained run in the real task: `maple eval runs/R [--episodes 10] [--perturb gravity=1.5]`.
    Eval(cmd_eval::EvalArgs),
    /// The run's deterministic policy as an ONNX model: `maple export runs/R --onnx policy.onnx`.
    Export(cmd_export::ExportArgs),
    /// Shapes, episodes, returns and normalised score of a dataset (D4RL HDF5, Minari, NPZ).
    Inspect(cmd_inspect::InspectArgs),
    /// MAPLE vs MOPO end to end on the built-in hopper dataset in minutes (start here).
    Quickstart(cmd_quickstart::QuickstartArgs),
    /// Learning curves (PNG/SVG) and a table of final scores over runs: `maple report runs/A runs/B`.
    Report(cmd_report::ReportArgs),
    /// Train an offline agent end to end: `maple train --algo maple --dataset D --env hopper --out runs/R`.
    Train(cmd_train::TrainArgs),
    /// Grids of training runs from a sweep file: plan, run locally, submit to Slurm, status.
    Sweep(sweep::SweepArgs),
    /// Appendix B: Treasure Explorer, adaptable vs conservative PPO policies, Theorem 1.
    Treasure(cmd_treasure::TreasureArgs),
}

fn main() {
    let cli = Cli::parse();
    let threads = maple_nn::parallel::set_threads(cli.threads);
    let result = match &cli.command {
        Command::Bench(a) => cmd_bench::run(a, threads),
        Command::Context(a) => cmd_context::run(a),
        Command::Collect(a) => cmd_collect::run(a),
        Command::Dynamics(a) => cmd_dynamics::run(a),
        Command::Eval(a) => cmd_eval::run(a),
        Command::Export(a) => cmd_export::run(a),
        Command::Inspect(a) => cmd_inspect::run(a),
        Command::Quickstart(a) => cmd_quickstart::run(a),
        Command::Report(a) => cmd_report::run(a),
        Command::Sweep(a) => sweep::run(a, threads),
        Command::Train(a) => cmd_train::run(a),
        Command::Treasure(a) => cmd_treasure::run(a),
    };
    if let Err(e) = result {
        eprint!("{}", errors::render(&e));
        std::process::exit(2);
    }
}
