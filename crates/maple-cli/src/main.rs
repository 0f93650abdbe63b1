//! The `maple` command-line tool: offline model-based RL (MAPLE) in Rust.
//!
//! Errors are printed with their cause chain and the process exits with status 2.

mod cmd_treasure;
mod plot;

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
    /// Appendix B: Treasure Explorer, adaptable vs conservative PPO policies, Theorem 1.
    Treasure(cmd_treasure::TreasureArgs),
}

fn main() {
    let cli = Cli::parse();
    maple_nn::parallel::set_threads(cli.threads);
    let result = match &cli.command {
        Command::Treasure(a) => cmd_treasure::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        for cause in e.chain().skip(1) {
            eprintln!("  caused by: {cause}");
        }
        std::process::exit(2);
    }
}
