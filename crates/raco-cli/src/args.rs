//! The flags the subcommands share: the output format, the dataset and builder flags (every
//! LG-UVI command), and those of the runtime commands (`eval`, `features`, `reproduce`,
//! `doctor`): what `setup.rs` turns into a [`crate::setup::Setup`], and what `eval.rs`,
//! `checkpoint.rs` and `record.rs` read. Kept apart from `main.rs` and the commands so that
//! they all depend on it, never on each other in a cycle.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use lguvi_core::lguvi::BuildConfig;
use lguvi_core::model::Split;
use raco_runtime::runner::Variant;

/// How results are printed on stdout.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Format {
    /// Aligned text tables for people.
    #[default]
    Table,
    /// The result file's JSON (with its provenance), for machines.
    Json,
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

/// The LG-UVI builder configuration the flags ask for.
pub fn build_config(b: &BuildArgs) -> BuildConfig {
    BuildConfig {
        seed: b.pool_seed,
        max_hard_distractors: b.max_hard_distractors,
        ..BuildConfig::default()
    }
}

pub fn parse_split(s: &str) -> Result<Split, String> {
    Split::parse(s).ok_or_else(|| {
        format!("unknown split `{s}` (train_seen, val_seen, val_unseen, test_unseen)")
    })
}

pub fn parse_variant(s: &str) -> Result<Variant, String> {
    s.parse()
        .map_err(|e: raco_runtime::names::UnknownName| e.to_string())
}

/// What every runtime command shares: data, backbone, bundle, map perturbation.
#[derive(Args, Debug, Clone)]
pub struct RuntimeArgs {
    #[command(flatten)]
    pub data: DataArgs,
    #[command(flatten)]
    pub build: BuildArgs,
    /// Model bundle folder (manifest.json + ONNX files). Default: $RACO_BUNDLE, else DIR/raco
    /// for --backbone learned:DIR, else the committed models/embedded of the repository this
    /// binary was built from.
    #[arg(long, value_name = "DIR")]
    pub bundle: Option<PathBuf>,
    /// Run without any bundle (only the model-free variants).
    #[arg(long, conflicts_with = "bundle")]
    pub no_bundle: bool,
    /// `simulated` (the embedded dataset's HETT-like backbone), `learned:DIR` (the learned
    /// two-stage backbone in DIR, e.g. models/learned-hett) or `replay:FILE` (recorded backbone
    /// outputs, JSONL).
    #[arg(long, default_value = "simulated", value_name = "B")]
    pub backbone: String,
    /// Seed of the simulated backbone's noise (of the learned backbone's observation noise).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub sim_seed: u64,
    /// The simulated backbone's parameter file (default: the compiled-in
    /// crates/raco-runtime/data/sim_hett_camera.toml; sim_hett.toml is the disc view); results name it by its sha256.
    #[arg(long, value_name = "FILE")]
    pub sim_params: Option<PathBuf>,
    /// Perturb RACO's runtime map: `delete=0.1`, `position=5`, `category=0.2` (comma-separated).
    #[arg(long, default_value = "none", value_name = "SPEC")]
    pub perturb: String,
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub perturb_seed: u64,
    /// Fly a bundle with a backbone other than the one its manifest says it was trained for
    /// (refused otherwise); every result file then records the mismatch.
    #[arg(long)]
    pub allow_backbone_mismatch: bool,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub rt: RuntimeArgs,
    #[arg(long, default_value = "test_unseen", value_parser = parse_split)]
    pub split: Split,
    /// base, pre-only, boundary-only, pre+boundary, full, full-no-type-filter, terminal-none,
    /// action-len-21, fixed-5m, scale-adaptive, nearest-type, nearest-type+geometry-terminal,
    /// full+confirm (needs a bundle with confirm.onnx).
    #[arg(long, default_value = "full", value_parser = parse_variant)]
    pub variant: Variant,
    /// Write everything (provenance, meta, scores, diagnostics) as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// table, json (what --json writes) or csv (the per-episode rows of every method), on stdout.
    #[arg(long, value_enum, default_value_t = crate::episodes::RowsFormat::Table)]
    pub format: crate::episodes::RowsFormat,
    #[command(flatten)]
    pub select: crate::episodes::SelectArgs,
    /// Write the variant's per-episode runs (trajectory, decisions) as JSONL; `raco-cli score
    /// --trajectories` reads it.
    #[arg(long, value_name = "FILE")]
    pub runs: Option<PathBuf>,
    /// Write base and the variant as one MCAP recording that Foxglove opens (scene, anchors,
    /// trajectories, decisions; docs/formats.md); `raco-cli score --trajectories` reads it.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Record the backbone's outputs for the variant's run (replay format).
    #[arg(long, value_name = "FILE")]
    pub record_backbone: Option<PathBuf>,
    #[arg(long, default_value_t = 1000, value_parser = crate::commands::parse_bootstrap)]
    pub bootstrap: usize,
    #[arg(long, default_value_t = 0)]
    pub bootstrap_seed: u64,
    /// Journal finished chunks of episodes to FILE; rerun with the same inputs to resume after
    /// an interruption (same output bytes). Removed when eval finishes.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct FeaturesArgs {
    #[command(flatten)]
    pub rt: RuntimeArgs,
    #[arg(long, default_value = "train_seen", value_parser = parse_split)]
    pub split: Split,
    /// Output folder for the tables (.npy) and tables.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The variant whose runs give the rows (default base: the frozen backbone alone). Training
    /// later stages on runs where the earlier stages act (e.g. pre-only) matches what they see
    /// online.
    #[arg(long, default_value = "base", value_parser = parse_variant)]
    pub variant: Variant,
}
