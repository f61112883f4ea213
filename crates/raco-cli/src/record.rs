//! `raco-cli eval --record FILE.mcap`: the eval's runs as one MCAP recording for Foxglove
//! (layout in `raco_runtime::record` and docs/formats.md).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context;

use lguvi_core::model::{EpisodeId, Split};
use lguvi_core::score::ScoreFile;
use lguvi_core::source::write_atomic;
use raco_runtime::record::{Recording, RunRecording, record_mcap};
use raco_runtime::runner::{EpisodeRun, Variant};

use crate::args::EvalArgs;
use crate::provenance::Provenance;
use crate::setup::Setup;

/// What the eval hands over: both runs with their score files.
pub struct Runs<'a> {
    pub split: Split,
    pub variant: Variant,
    pub base: &'a [(EpisodeId, EpisodeRun)],
    pub f_base: &'a ScoreFile,
    pub runs: &'a [(EpisodeId, EpisodeRun)],
    pub f_var: &'a ScoreFile,
}

/// Seeds, hashes and versions of the run, for the `raco.provenance` metadata record.
/// The run's own provenance (version, git revision, config hash, seeds: the object every result
/// file carries) comes first, flattened to strings.
pub fn provenance(
    s: &Setup,
    a: &EvalArgs,
    variant: Variant,
    run: &Provenance,
) -> BTreeMap<String, String> {
    let mut p = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        p.insert(k.to_string(), v);
    };
    put("tool", format!("raco-cli {}", env!("CARGO_PKG_VERSION")));
    put("git_revision", run.git_revision.to_string());
    put(
        "git_dirty",
        run.git_dirty
            .map_or("unknown".to_string(), |d| d.to_string()),
    );
    put("command", run.command.clone());
    put("config_hash", run.config_hash.clone());
    for (k, v) in &run.seeds {
        put(&format!("seed.{k}"), v.to_string());
    }
    put("split", a.split.as_str().to_string());
    put("variant", variant.as_str().to_string());
    put("data", s.ds.source.clone());
    put("data_hash", s.ds.data_hash.clone());
    put("backbone", s.session.backbone_label.clone());
    put("sim_seed", a.rt.sim_seed.to_string());
    put("perturb", a.rt.perturb.clone());
    put("perturb_seed", a.rt.perturb_seed.to_string());
    put("bootstrap", a.bootstrap.max(1).to_string());
    put("bootstrap_seed", a.bootstrap_seed.to_string());
    put("bundle", s.bundle_note.clone());
    if let Some(m) = &s.session.models {
        p.extend(raco_runtime::record::bundle_provenance(&m.bundle));
    }
    p
}

pub fn write_recording(
    path: &Path,
    s: &Setup,
    a: &EvalArgs,
    run: &Provenance,
    r: &Runs<'_>,
) -> anyhow::Result<()> {
    let eps =
        s.ds.splits
            .get(&r.split)
            .map(|e| e.episodes.as_slice())
            .unwrap_or(&[]);
    let vname = format!("raco-{}", r.variant.as_str());
    let base = RunRecording {
        label: "base",
        method: "raco-base",
        variant: Variant::Base,
        role: "base",
        runs: r.base,
        scores: Some(r.f_base),
    };
    let variant = RunRecording {
        label: r.variant.as_str(),
        method: &vname,
        variant: r.variant,
        role: "variant",
        runs: r.runs,
        scores: Some(r.f_var),
    };
    // With --variant base the two runs are one: record it once, as the variant.
    let runs = if r.variant == Variant::Base {
        vec![variant]
    } else {
        vec![base, variant]
    };
    let bytes = record_mcap(&Recording {
        split: r.split,
        episodes: eps,
        scenes: &s.scenes,
        build: crate::args::build_config(&a.rt.build),
        world: &s.session.world,
        maps: &s.session.maps,
        runs,
        provenance: provenance(s, a, r.variant, run),
    })?;
    write_atomic(path, &bytes).with_context(|| format!("cannot write {}", path.display()))
}
