//! `raco-cli`: LG-UVI from the command line.
//!
//! Results go to stdout (tables, or `--format json`; `--json FILE` writes a result file with its
//! provenance), logs and progress to stderr (`-q` silences them, `-v` adds detail). Exit codes:
//! 0 success, 1 bad input (one line naming file, record and field; usage errors too), 2
//! internal error (a bug). Options may come from a TOML file (`--config`), see `config.rs` and
//! docs/cli.md.

#[macro_use]
mod out;

mod args;
mod calibrate;
mod checkpoint;
mod commands;
mod config;
mod data;
mod doctor;
mod episodes;
mod eval;
mod logging;
mod paths;
mod plot;
mod progress;
mod provenance;
mod record;
mod render;
mod reproduce;
mod seeds;
mod setup;
mod table;

use std::ffi::OsString;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Args, CommandFactory, FromArgMatches, Parser, Subcommand};

use args::{BuildArgs, DataArgs, Format};

#[derive(Parser)]
#[command(
    name = "raco-cli",
    version = env!("RACO_VERSION_TEXT"),
    about = "LG-UVI benchmark and RACO runtime for inspection-oriented UAV VLN"
)]
struct Cli {
    #[command(flatten)]
    global: GlobalArgs,
    #[command(subcommand)]
    command: Command,
}

/// Options every subcommand takes (before or after its name).
// The field docs are clap's help text, where `[eval]` names a TOML table, not an item.
#[allow(rustdoc::broken_intra_doc_links)]
#[derive(Args, Debug)]
#[command(next_help_heading = "Global options")]
struct GlobalArgs {
    /// No progress bars and no notes: only results (stdout) and errors (stderr).
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// More notes on stderr: timings, files read and written (-vv: everything).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Worker threads (default: all cores). Results are byte-identical at any count.
    #[arg(long, global = true, value_name = "N")]
    threads: Option<usize>,
    /// Read options from a TOML file: one table per subcommand ([eval], [score], ...), shared
    /// keys at the top level; the command line overrides the file.
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print the subcommand's effective configuration as TOML (every option, defaults
    /// included) and exit without running it.
    #[arg(long, global = true)]
    show_config: bool,
}

#[derive(Subcommand)]
enum Command {
    /// Write the embedded synthetic dataset in the real CityNav/CityRefer layout.
    Synth {
        /// Output folder (cityrefer/, citynav/ and lguvi_synth/, the generator's world files).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Seed of the embedded dataset (the other subcommands' option of the same name).
        /// `--seed` is its old spelling, still accepted.
        #[arg(long, alias = "seed", default_value_t = lguvi_core::synth::DEFAULT_SEED, value_name = "N")]
        embedded_seed: u64,
        /// Scale of the embedded dataset (1 = the paper's episode counts). `--scale` is its old
        /// spelling, still accepted.
        #[arg(long, alias = "scale", default_value_t = lguvi_core::synth::DEFAULT_SCALE, value_name = "S")]
        embedded_scale: f64,
        /// Write into an --out folder that is not empty (its dataset files are replaced).
        #[arg(long)]
        force: bool,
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
        /// table or json (stdout).
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
    },
    /// Score a method's trajectories on one split.
    Score(commands::ScoreArgs),
    /// Paired comparison of two result files (B − A) on the same episodes.
    Compare(commands::CompareArgs),
    /// Run RACO online on a split (base and a variant) and print the paper's tables.
    Eval(args::EvalArgs),
    /// Export the runtime's feature tables and offline labels (training input).
    Features(args::FeaturesArgs),
    /// Every paper table and figure in one run, at the paper's scale by default (--embedded-scale
    /// 1): report.md, report.json, report.html, figures/.
    #[command(mut_arg("embedded_scale", |a| a.default_value("1")))]
    Reproduce(reproduce::ReproduceArgs),
    /// One episode's top-down map (the report's Fig. 3 drawing) as SVG, PNG or PDF.
    Plot(plot::PlotArgs),
    /// The multi-seed headline: base vs RACO over world × simulator × training seeds, mean ±
    /// spread with both intervals per cell (seeds.md, seeds.json).
    Seeds(seeds::SeedsArgs),
    /// Set the simulated backbone's fitted parameters from Train Seen and the published figures;
    /// write the parameter file (docs/raco.md, How the simulator was set).
    CalibrateSim(calibrate::CalibrateArgs),
    /// Check that eval can run here: ONNX Runtime, the model bundle, the dataset, the threads.
    Doctor(doctor::DoctorArgs),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell) on stdout.
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth {
            out,
            embedded_seed,
            embedded_scale,
            force,
        } => commands::synth(&out, embedded_seed, embedded_scale, force),
        Command::Build { data, build, out } => commands::build(&data, &build, &out),
        Command::Stats {
            data,
            build,
            json,
            format,
        } => commands::stats(&data, &build, json.as_deref(), format),
        Command::Score(args) => commands::score(&args),
        Command::Compare(args) => commands::compare(&args),
        Command::Eval(args) => eval::eval(&args),
        Command::Features(args) => eval::features(&args),
        Command::Reproduce(args) => reproduce::reproduce(&args),
        Command::Plot(args) => plot::plot(&args),
        Command::Seeds(args) => seeds::seeds(&args),
        Command::CalibrateSim(args) => calibrate::calibrate(&args),
        Command::Doctor(args) => doctor::doctor(&args),
        Command::Completions { shell } => {
            let mut out = Vec::new();
            clap_complete::generate(shell, &mut Cli::command(), "raco-cli", &mut out);
            use std::io::Write as _;
            std::io::stdout()
                .lock()
                .write_all(&out)
                .context("cannot write the completion script to stdout")
        }
    }
}

/// The most worker threads a run starts, per core: more only add contention (10000 threads
/// took > 120 s on a run 2 threads finish in 0.1 s). docs/cli.md.
pub const THREADS_PER_CORE_CAP: usize = 4;

/// The thread count a request gets: at least 1, at most [`THREADS_PER_CORE_CAP`] × `cores`.
fn capped_threads(requested: usize, cores: usize) -> usize {
    requested.clamp(1, THREADS_PER_CORE_CAP * cores.max(1))
}

/// One rayon pool for the whole run, sized by `--threads`, else `RAYON_NUM_THREADS`, else all
/// cores; a count over the cap is lowered to it with a warning.
fn init_threads(n: Option<usize>) -> anyhow::Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    let (requested, source) = match n {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => (n, "--threads"),
        None => match std::env::var("RAYON_NUM_THREADS") {
            Ok(v) => match v.trim().parse::<usize>() {
                // rayon reads 0 as "all cores".
                Ok(0) => (cores, "RAYON_NUM_THREADS"),
                Ok(n) => (n, "RAYON_NUM_THREADS"),
                Err(_) => bail!("RAYON_NUM_THREADS={v:?} is not a whole number of threads"),
            },
            Err(_) => (cores, "the core count"),
        },
    };
    let threads = capped_threads(requested, cores);
    if threads != requested {
        log::warn!(
            "{source} {requested} lowered to {threads} threads ({THREADS_PER_CORE_CAP} per core, {cores} cores)"
        );
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .context("cannot start the worker threads")?;
    Ok(())
}

/// What the process ends with.
#[derive(Debug, PartialEq, Eq)]
enum Outcome {
    /// Ran (or printed help / version / the configuration).
    Done,
    /// A usage error, a bad config file or bad input: exit 1.
    BadInput,
}

fn parse_and_run(raw: Vec<OsString>) -> anyhow::Result<Outcome> {
    let mut cmd = Cli::command().args_override_self(true);
    let argv = config::expand(&mut cmd, raw)?;
    // Usage errors are bad input (exit 1), not clap's default 2, which we keep for bugs.
    let matches = match cmd.try_get_matches_from_mut(argv) {
        Ok(m) => m,
        Err(e) => {
            let printed = e.print();
            if e.use_stderr() {
                return Ok(Outcome::BadInput);
            }
            // --help / --version go to stdout: a failed write is reported like any other.
            printed.map_err(|io| anyhow::Error::new(out::StdoutError(io)))?;
            return Ok(Outcome::Done);
        }
    };
    let cli = Cli::from_arg_matches(&matches).map_err(|e| anyhow::anyhow!("{e}"))?;
    logging::init(cli.global.quiet, cli.global.verbose);
    let (name, sub_m) = matches.subcommand().context("no subcommand")?;
    let sub = cmd.find_subcommand(name).context("no subcommand")?;
    let effective = config::Effective::from_matches(sub, sub_m)?;
    if cli.global.show_config {
        out!("{}", effective.show())?;
        out::flush()?;
        return Ok(Outcome::Done);
    }
    provenance::set_context(provenance::RunContext {
        command: effective.command.clone(),
        config_hash: effective.hash(),
        seeds: effective.seeds(),
    });
    if let Some(c) = &cli.global.config {
        paths::set_config_file(c);
    }
    init_threads(cli.global.threads)?;
    run(cli)?;
    out::flush()?;
    Ok(Outcome::Done)
}

/// The exit code of a run: 0 done, 1 bad input (an error returned), 2 a bug (a panic).
/// A closed stdout (broken pipe) is a normal end: 0 and no message. The error line itself is
/// written without `eprintln!`, which would panic (exit 101) on a full or closed stderr.
fn exit_code(r: std::thread::Result<anyhow::Result<Outcome>>) -> u8 {
    match r {
        Ok(Ok(Outcome::Done)) => 0,
        Ok(Ok(Outcome::BadInput)) => 1,
        Ok(Err(e)) if out::stdout_error(&e).is_some_and(out::StdoutError::is_broken_pipe) => 0,
        Ok(Err(e)) => {
            let _ = writeln!(std::io::stderr().lock(), "error: {e:#}");
            1
        }
        Err(_) => {
            let _ = writeln!(
                std::io::stderr().lock(),
                "internal error (a bug): please report it with the command you ran"
            );
            2
        }
    }
}

fn main() -> ExitCode {
    let raw: Vec<OsString> = std::env::args_os().collect();
    let result = std::panic::catch_unwind(|| parse_and_run(raw));
    // A command that ends early (an error) waits for ONNX Runtime's loading thread, if it started one.
    setup::wait_for_onnx_runtime();
    ExitCode::from(exit_code(result))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_exit_1_and_panics_exit_2() {
        assert_eq!(exit_code(Ok(Ok(Outcome::Done))), 0);
        assert_eq!(exit_code(Ok(Ok(Outcome::BadInput))), 1);
        assert_eq!(exit_code(Ok(Err(anyhow::anyhow!("bad record")))), 1);
        let panicked = std::panic::catch_unwind(|| -> anyhow::Result<Outcome> {
            panic!("a bug");
        });
        assert_eq!(exit_code(panicked), 2);
    }

    #[test]
    fn thread_counts_are_capped_at_a_multiple_of_the_cores() {
        assert_eq!(capped_threads(1, 2), 1);
        assert_eq!(capped_threads(8, 2), 8);
        assert_eq!(capped_threads(9, 2), 8);
        assert_eq!(capped_threads(10_000, 2), 8);
        assert_eq!(capped_threads(5, 0), 4);
    }

    #[test]
    fn a_broken_pipe_exits_0_and_a_full_stdout_1() {
        let broken = anyhow::Error::new(out::StdoutError(std::io::Error::from(
            std::io::ErrorKind::BrokenPipe,
        )));
        assert_eq!(exit_code(Ok(Err(broken.context("printing")))), 0);
        let full = anyhow::Error::new(out::StdoutError(std::io::Error::from_raw_os_error(28)));
        assert_eq!(exit_code(Ok(Err(full))), 1);
    }

    #[test]
    fn the_command_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
