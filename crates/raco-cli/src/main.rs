//! `raco-cli`: LG-UVI from the command line.
//!
//! Results go to stdout (plain tables; `--json FILE` for machines), logs to stderr. Exit codes:
//! 0 success, 1 bad input (one line naming file, record and field), 2 internal error.

mod commands;
mod data;
mod eval;
mod record;
mod report;
mod reproduce;
mod table;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "raco-cli",
    version,
    about = "LG-UVI benchmark and RACO runtime for inspection-oriented UAV VLN"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Where the dataset comes from and how dirty records are treated.
#[derive(Args, Clone, Debug)]
pub struct DataArgs {
    /// Dataset root in the CityNav/CityRefer layout (cityrefer/objects.json, citynav/citynav_{split}.json).
    /// Without it, the embedded synthetic dataset is generated in memory.
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Seed of the embedded dataset (only without --data).
    #[arg(long, default_value_t = lguvi_core::synth::DEFAULT_SEED, value_name = "N")]
    pub embedded_seed: u64,
    /// Scale of the embedded dataset (only without --data).
    #[arg(long, default_value_t = lguvi_core::synth::DEFAULT_SCALE, value_name = "S")]
    pub embedded_scale: f64,
    /// Report malformed records and go on, instead of refusing the dataset at the first one.
    #[arg(long)]
    pub skip_bad_records: bool,
    /// Keep episodes whose marker is more than 30 m from the target (CityNav drops them).
    #[arg(long)]
    pub no_marker_filter: bool,
    /// Take the instruction from objects.json `descriptions[desc_id]` (legacy CityNav behaviour)
    /// instead of the episode record's `descriptions[0]`.
    #[arg(long)]
    pub legacy_instruction: bool,
}

/// LG-UVI builder parameters.
#[derive(Args, Clone, Debug)]
pub struct BuildArgs {
    /// Seed of the candidate-pool order.
    #[arg(long = "pool-seed", default_value_t = 0, value_name = "N")]
    pub pool_seed: u64,
    /// Maximum number of hard distractors per episode.
    #[arg(long, default_value_t = 15, value_name = "N")]
    pub max_hard_distractors: usize,
}

#[derive(Subcommand)]
enum Command {
    /// Write the embedded synthetic dataset in the real CityNav/CityRefer layout.
    Synth {
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        #[arg(long, default_value_t = lguvi_core::synth::DEFAULT_SEED)]
        seed: u64,
        #[arg(long, default_value_t = lguvi_core::synth::DEFAULT_SCALE)]
        scale: f64,
    },
    /// Build LG-UVI: one JSONL record per episode per split, plus a build report.
    Build {
        #[command(flatten)]
        data: DataArgs,
        #[command(flatten)]
        build: BuildArgs,
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    /// Print the paper's Table 1 (LG-UVI statistics) and the data accounting.
    Stats {
        #[command(flatten)]
        data: DataArgs,
        #[command(flatten)]
        build: BuildArgs,
        /// Also write the statistics as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
    },
    /// Score a method's trajectories on one split.
    Score(commands::ScoreArgs),
    /// Paired comparison of two result files (B − A) on the same episodes.
    Compare(commands::CompareArgs),
    /// Run RACO online on a split (base and a variant) and print the paper's tables.
    Eval(eval::EvalArgs),
    /// Export the runtime's feature tables and offline labels (training input).
    Features(eval::FeaturesArgs),
    /// Every paper table and figure in one run: report.md, report.json, report.html, figures/.
    Reproduce(reproduce::ReproduceArgs),
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth { out, seed, scale } => commands::synth(&out, seed, scale),
        Command::Build { data, build, out } => commands::build(&data, &build, &out),
        Command::Stats { data, build, json } => commands::stats(&data, &build, json.as_deref()),
        Command::Score(args) => commands::score(&args),
        Command::Compare(args) => commands::compare(&args),
        Command::Eval(args) => eval::eval(&args),
        Command::Features(args) => eval::features(&args),
        Command::Reproduce(args) => reproduce::reproduce(&args),
    }
}

fn main() -> ExitCode {
    // Usage errors are bad input (exit 1), not clap's default 2, which we keep for bugs.
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 1 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match std::panic::catch_unwind(|| run(cli)) {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
        Err(_) => {
            eprintln!("internal error (a bug): please report it with the command you ran");
            ExitCode::from(2)
        }
    }
}
