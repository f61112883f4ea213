//! `reproduce`'s options and the fixed plan of its runs: the splits of the main results and of
//! the ablations, and the map perturbations of Table S4.

use std::path::PathBuf;

use clap::Args;

use lguvi_core::model::Split;
use lguvi_core::stats::Bootstrap;

use crate::args::RuntimeArgs;

pub const MAIN_SPLITS: [Split; 3] = [Split::ValSeen, Split::ValUnseen, Split::TestUnseen];
pub const ABLATION_SPLITS: [Split; 2] = [Split::ValSeen, Split::ValUnseen];
/// (spec for `Perturbation::parse`, row name in Table S4).
pub const PERTURBATIONS: [(&str, &str); 7] = [
    ("delete=0.1", "Delete 10%"),
    ("delete=0.2", "Delete 20%"),
    ("delete=0.3", "Delete 30%"),
    ("position=5", "Position noise 5 m"),
    ("position=10", "Position noise 10 m"),
    ("category=0.1", "Category noise 10%"),
    ("category=0.2", "Category noise 20%"),
];

#[derive(Args, Debug, Clone)]
pub struct ReproduceArgs {
    #[command(flatten)]
    pub rt: RuntimeArgs,
    /// Output folder: report.md, report.json, report.html, figures/, cache/.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1000, value_parser = crate::commands::parse_bootstrap)]
    pub bootstrap: usize,
    #[arg(long, default_value_t = 0)]
    pub bootstrap_seed: u64,
    /// Recompute every run (the cache is rewritten).
    #[arg(long)]
    pub no_cache: bool,
    /// Also the multi-seed grid of `raco-cli seeds` (world seeds 0-2 x simulator seeds 0-2 x the
    /// bundles of models/embedded and models/seeds, at this scale): a section "Over seeds" and
    /// OUT/seeds.json. Not cached.
    #[arg(long)]
    pub seeds: bool,
}

/// reproduce's default `--embedded-scale` (the paper's episode counts; `main.rs` sets it).
pub const DEFAULT_SCALE: f64 = 1.0;

impl ReproduceArgs {
    /// With `--data`, the embedded scale is not used, and reproduce's own default (1) must not
    /// read as a scale given beside `--data` (which `data.rs` refuses): it becomes the other
    /// commands' default. As everywhere, a scale typed equal to the default is not told apart.
    pub fn with_data_defaults(&self) -> ReproduceArgs {
        let mut a = self.clone();
        if a.rt.data.data.is_some() && a.rt.data.embedded_scale.to_bits() == DEFAULT_SCALE.to_bits()
        {
            a.rt.data.embedded_scale = lguvi_core::synth::DEFAULT_SCALE;
        }
        a
    }

    /// The paired bootstrap of every interval in the report.
    pub fn boot(&self) -> Bootstrap {
        Bootstrap {
            samples: self.bootstrap.max(1),
            seed: self.bootstrap_seed,
        }
    }
}
