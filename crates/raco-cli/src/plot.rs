//! `raco-cli plot`: one episode's top-down map, drawn by the same code as the report's Fig. 3
//! (`reproduce::figures::episode_svg`): footprints, the inspection zone, hard distractors, the
//! base and RACO flights, the anchors, g0, the corrected goal, the handoff and both stops. The
//! episode is flown here (base and `--variant`) with the data, bundle and backbone flags of
//! `eval`; the file's extension picks SVG, PNG or PDF.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;

use lguvi_core::metrics::{Association, Profile};
use lguvi_core::model::{EpisodeId, Split};
use lguvi_core::score::{ScoreOptions, score_split};
use lguvi_core::source::write_atomic;
use lguvi_core::stats::Bootstrap;
use raco_runtime::eval::trajectories;
use raco_runtime::runner::Variant;
use raco_runtime::session::RunRequest;

use crate::args::{RuntimeArgs, parse_split, parse_variant};
use crate::reproduce::cache::decision;
use crate::reproduce::figures::episode_svg;
use crate::setup::{session_error, setup};

#[derive(Args, Debug)]
pub struct PlotArgs {
    #[command(flatten)]
    pub rt: RuntimeArgs,
    /// The episode, as its id in every result file: "('birmingham_block_5', 1, 1)".
    #[arg(long, value_name = "ID")]
    pub episode: String,
    /// The variant flown beside RACO-Base (as in eval).
    #[arg(long, default_value = "full", value_parser = parse_variant)]
    pub variant: Variant,
    /// The split the episode is in (default: the one loaded split that has it).
    #[arg(long, value_parser = parse_split)]
    pub split: Option<Split>,
    /// The figure: FILE.svg, FILE.png (300 dpi) or FILE.pdf, one column (3.5 in) wide.
    #[arg(long, value_name = "F.{svg,png,pdf}")]
    pub out: PathBuf,
}

/// The format `--out` names by its extension.
fn format_of(out: &Path) -> anyhow::Result<&'static str> {
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("svg") => Ok("svg"),
        Some("png") => Ok("png"),
        Some("pdf") => Ok("pdf"),
        _ => bail!(
            "--out {}: the file name must end in .svg, .png or .pdf",
            out.display()
        ),
    }
}

pub fn plot(a: &PlotArgs) -> anyhow::Result<()> {
    let fmt = format_of(&a.out)?;
    crate::paths::runtime_inputs(&a.rt)
        .output("--out", &a.out)
        .check()?;
    let id = EpisodeId::parse_tuple_repr(&a.episode).with_context(|| {
        format!(
            "--episode {}: not an episode id (the tuple repr, e.g. ('birmingham_block_5', 1, 1))",
            a.episode
        )
    })?;
    let mut s = setup(&a.rt)?;
    s.session
        .check(a.variant, false)
        .map_err(|e| session_error(e, a.rt.no_bundle))?;
    let split = find_split(&s.ds, &id, a.split)?;
    // The split is cut to the episode: it is flown and scored alone (each episode's flight does
    // not depend on the others, so it is the flight eval and reproduce fly).
    let sd =
        s.ds.splits
            .get_mut(&split)
            .with_context(|| format!("split {split} is not loaded"))?;
    sd.episodes.retain(|e| e.id == id);
    let ep = sd
        .episodes
        .first()
        .cloned()
        .with_context(|| format!("--episode {id}: not in {split}"))?;
    let fly = |v: Variant| -> anyhow::Result<_> {
        let runs = s.run(std::slice::from_ref(&ep), &RunRequest::result(v), &|| {})?;
        let method = format!("raco-{}", v.as_str());
        let opts = ScoreOptions {
            profile: Profile::Hett2d,
            build: crate::args::build_config(&a.rt.build),
            bootstrap: Bootstrap {
                samples: 1,
                seed: 0,
            },
            allow_missing: false,
            association: Association::Claim,
        };
        let sc = score_split(
            &s.ds,
            &s.scenes,
            split,
            &trajectories(&runs, &method),
            &method,
            &opts,
        )?;
        let (_, run) = runs.first().context("the runtime returned no run")?;
        let m = sc
            .episodes
            .first()
            .cloned()
            .context("the episode was not scored")?;
        Ok((decision(run, true), m))
    };
    let (bd, bm) = fly(Variant::Base)?;
    let (vd, vm) = fly(a.variant)?;
    let cfg = crate::args::build_config(&a.rt.build);
    let title = format!("RACO-Base and raco-{} on {split}", a.variant.as_str());
    let svg = episode_svg(&s, &cfg, &title, &ep, (&bd, &bm), (&vd, &vm))?;
    let bytes = crate::render::as_format(&svg, fmt, &format!("--out {}", a.out.display()))?;
    write_atomic(&a.out, &bytes).with_context(|| format!("cannot write {}", a.out.display()))?;
    outln!(
        "wrote {} (episode {id}, {split}, base and {})",
        a.out.display(),
        a.variant.as_str()
    )?;
    Ok(())
}

/// The split that holds `id`: `want` if given (an error if the episode is not there), else the
/// only loaded split that has it.
fn find_split(
    ds: &lguvi_core::model::Dataset,
    id: &EpisodeId,
    want: Option<Split>,
) -> anyhow::Result<Split> {
    let has = |sp: &Split| {
        ds.splits
            .get(sp)
            .is_some_and(|d| d.episodes.iter().any(|e| &e.id == id))
    };
    if let Some(sp) = want {
        let n = ds.splits.get(&sp).map_or(0, |d| d.episodes.len());
        if !has(&sp) {
            bail!("--episode {id}: not an episode of {sp} ({n} episodes)");
        }
        return Ok(sp);
    }
    let found: Vec<Split> = ds.splits.keys().filter(|sp| has(sp)).copied().collect();
    match found.as_slice() {
        [sp] => Ok(*sp),
        [] => {
            let n: usize = ds.splits.values().map(|d| d.episodes.len()).sum();
            bail!("--episode {id}: not an episode of any loaded split ({n} episodes)")
        }
        many => bail!(
            "--episode {id}: in several splits ({}); pass --split",
            many.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}
