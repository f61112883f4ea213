//! `raco-cli eval --checkpoint FILE`: an interrupted eval resumes where it stopped.
//!
//! The split's episodes run in fixed chunks of [`CHUNK_EPISODES`], whatever the thread count.
//! Each finished chunk (its base runs, its variant runs and, with `--record-backbone`, the
//! backbone's records) is appended to the journal as one JSON line and flushed to disk. The
//! journal's first line is a header whose `key` is the sha256 of every setting that determines
//! the runs (data hash and loader flags, split, variant, backbone and its seed or replay file,
//! bundle manifest, perturbation, the episode list, the chunk size, the tool version).
//!
//! On a rerun with the same key the finished chunks are read back and only the rest runs; a
//! journal of another configuration is refused, naming the first setting that differs. A torn
//! last line (the process was killed mid-write) is dropped and its chunk run again; any other
//! damage is refused with its line. Each episode's run depends on that episode alone and JSON
//! round-trips every number exactly (serde_json's `float_roundtrip`), so the outputs are
//! byte-identical to an uninterrupted run's. The journal is removed once eval has written its
//! outputs: it is a way to finish one run, not a cache (`reproduce` has one).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

use lguvi_core::hash::sha256_hex;
use lguvi_core::model::{EpisodeId, Split};
use raco_runtime::backbone::{Backbone, BackboneRecord, Recorder};
use raco_runtime::runner::{EpisodeRun, Variant};
use raco_runtime::session::RunRequest;

use crate::args::EvalArgs;
use crate::setup::{Setup, progress};

pub const FORMAT: &str = "raco-eval-checkpoint/1";
/// Episodes per journal line. Fixed, so a journal written at one thread count resumes at another.
pub const CHUNK_EPISODES: usize = 32;

#[derive(Serialize, Deserialize)]
struct Header {
    format: String,
    key: String,
    chunk_episodes: usize,
    chunks: usize,
    settings: BTreeMap<String, String>,
}

#[derive(Serialize, Deserialize)]
struct Chunk {
    chunk: usize,
    /// The chunk's episode ids, checked on resume.
    episodes: Vec<String>,
    base: Vec<EpisodeRun>,
    variant: Vec<EpisodeRun>,
    backbone: Vec<BackboneRecord>,
}

/// Both runs of a split and, when recorded, the backbone's outputs (sorted by key).
pub struct Pair {
    pub base: Vec<(EpisodeId, EpisodeRun)>,
    pub variant: Vec<(EpisodeId, EpisodeRun)>,
    pub backbone: Vec<BackboneRecord>,
}

fn settings(
    s: &Setup,
    a: &EvalArgs,
    split: Split,
    variant: Variant,
) -> anyhow::Result<BTreeMap<String, String>> {
    let eps = s.ds.splits.get(&split).map_or(&[][..], |e| &e.episodes);
    let ids: Vec<String> = eps.iter().map(|e| e.id.to_string()).collect();
    let replay = match a.rt.backbone.strip_prefix("replay:") {
        Some(f) => lguvi_core::source::sha256_input(
            std::path::Path::new(f),
            lguvi_core::source::InputKind::Replay,
        )
        .with_context(|| format!("cannot read {f}"))?,
        None => "none".to_string(),
    };
    let bundle = match &s.session.models {
        Some(m) => m.bundle.manifest_sha256().to_string(),
        None => "none".to_string(),
    };
    let d = &a.rt.data;
    let pairs = [
        ("tool", format!("raco-cli {}", env!("CARGO_PKG_VERSION"))),
        // The code: a resume after a rebuild must not mix chunks of two versions.
        ("source", env!("RACO_SOURCE_HASH").to_string()),
        ("data_hash", s.ds.data_hash.clone()),
        (
            "data_flags",
            format!(
                "skip_bad_records={} no_marker_filter={} legacy_instruction={}",
                d.skip_bad_records, d.no_marker_filter, d.legacy_instruction
            ),
        ),
        ("split", split.to_string()),
        ("variant", variant.as_str().to_string()),
        ("backbone", s.session.backbone_label.clone()),
        ("replay_sha256", replay),
        ("bundle_manifest_sha256", bundle),
        (
            "perturb",
            format!("{} (seed {})", a.rt.perturb, a.rt.perturb_seed),
        ),
        ("record_backbone", a.record_backbone.is_some().to_string()),
        (
            "episodes",
            format!("{} ({})", ids.len(), sha256_hex(ids.join("\n").as_bytes())),
        ),
        ("chunk_episodes", CHUNK_EPISODES.to_string()),
    ];
    Ok(pairs.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
}

/// Reads the finished chunks of an existing journal; returns them and the byte length of the
/// journal's sound part.
fn read_journal(path: &Path, header: &Header) -> anyhow::Result<Option<(Vec<Chunk>, u64)>> {
    let bytes =
        match lguvi_core::source::read_input(path, lguvi_core::source::InputKind::Checkpoint) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
        };
    let p = path.display();
    let mut chunks = Vec::new();
    let mut good = 0usize;
    let mut start = 0usize;
    let mut line_no = 0usize;
    while start < bytes.len() {
        line_no += 1;
        let Some(len) = bytes[start..].iter().position(|b| *b == b'\n') else {
            // No newline: the last write was cut short. That chunk runs again. A first line
            // cut short must be the start of this run's header, or the file is something else
            // (a result file named by mistake), which is not overwritten.
            if line_no == 1 {
                let expected = serde_json::to_vec(header).context("serialising the header")?;
                if !expected.starts_with(&bytes[start..]) {
                    bail!(
                        "checkpoint line 1: not a checkpoint journal (refusing to overwrite it): {p}"
                    );
                }
            }
            break;
        };
        let line = &bytes[start..start + len];
        let end = start + len + 1;
        let last = end == bytes.len();
        if line_no == 1 {
            let found: Header = serde_json::from_slice(line).map_err(|e| {
                anyhow::anyhow!("checkpoint line 1: not a checkpoint header ({e}): {p}")
            })?;
            if found.format != FORMAT {
                bail!(
                    "checkpoint line 1, field `format`: {:?}, this tool writes {FORMAT:?}: {p}",
                    found.format
                );
            }
            if found.key != header.key {
                let diff = header
                    .settings
                    .iter()
                    .find(|(k, v)| found.settings.get(*k) != Some(*v))
                    .map(|(k, v)| {
                        format!(
                            "`{k}` is {} there, {v} here",
                            found.settings.get(k).map_or("absent", String::as_str)
                        )
                    })
                    .unwrap_or_else(|| "the settings key differs".to_string());
                bail!(
                    "checkpoint was written by another configuration ({diff}); remove it or give another --checkpoint: {p}"
                );
            }
        } else {
            match serde_json::from_slice::<Chunk>(line) {
                Ok(c) if c.chunk == chunks.len() => chunks.push(c),
                Ok(c) => bail!(
                    "checkpoint line {line_no}, field `chunk`: {} where {} was expected: {p}",
                    c.chunk,
                    chunks.len()
                ),
                // A torn final line can still end in a newline only if the kill fell between
                // the two writes; treat a bad last line like a missing newline.
                Err(_) if last => break,
                Err(e) => bail!("checkpoint line {line_no}: damaged chunk ({e}): {p}"),
            }
        }
        good = end;
        start = end;
    }
    if good == 0 {
        return Ok(None);
    }
    Ok(Some((chunks, good as u64)))
}

fn append(f: &mut std::fs::File, value: &impl Serialize, path: &Path) -> anyhow::Result<()> {
    let mut line = serde_json::to_vec(value).context("serialising a checkpoint chunk")?;
    line.push(b'\n');
    f.write_all(&line)
        .and_then(|()| f.sync_data())
        .with_context(|| format!("cannot write the checkpoint {}", path.display()))
}

/// A result run of `variant` through `backbone`.
fn request(variant: Variant, backbone: &dyn Backbone) -> RunRequest<'_> {
    RunRequest {
        backbone: Some(backbone),
        ..RunRequest::result(variant)
    }
}

/// Runs base and `variant` on `split` chunk by chunk, resuming from the journal at `path`.
pub fn run_resumable(
    s: &Setup,
    a: &EvalArgs,
    split: Split,
    variant: Variant,
    path: &Path,
) -> anyhow::Result<Pair> {
    let eps = s.ds.splits.get(&split).map_or(&[][..], |e| &e.episodes);
    let n_chunks = eps.len().div_ceil(CHUNK_EPISODES);
    let settings = settings(s, a, split, variant)?;
    let key = sha256_hex(&serde_json::to_vec(&settings).context("hashing the settings")?);
    let header = Header {
        format: FORMAT.to_string(),
        key,
        chunk_episodes: CHUNK_EPISODES,
        chunks: n_chunks,
        settings,
    };
    let p = path.display();
    let (mut done, mut file) = match read_journal(path, &header)? {
        Some((chunks, good)) => {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .with_context(|| format!("cannot open the checkpoint {p}"))?;
            // Drop a torn last line before appending after it.
            f.set_len(good)
                .with_context(|| format!("cannot truncate the checkpoint {p}"))?;
            let mut f = f;
            std::io::Seek::seek(&mut f, std::io::SeekFrom::End(0))
                .with_context(|| format!("cannot seek in the checkpoint {p}"))?;
            log::info!(
                "resuming from {p}: {} of {n_chunks} chunks done",
                chunks.len()
            );
            (chunks, f)
        }
        None => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("cannot create {}", dir.display()))?;
            }
            let mut f = std::fs::File::create(path)
                .with_context(|| format!("cannot create the checkpoint {p}"))?;
            append(&mut f, &header, path)?;
            (Vec::new(), f)
        }
    };
    if done.len() > n_chunks {
        bail!(
            "checkpoint line {}: more chunks than the split has: {p}",
            n_chunks + 2
        );
    }
    let left = eps.len() - (done.len() * CHUNK_EPISODES).min(eps.len());
    let flights = if variant == Variant::Base { 1 } else { 2 };
    let pb = progress(
        flights * left,
        &format!("{split} base+{}", variant.as_str()),
    );
    let tick = || pb.inc(1);
    let backbone: &dyn Backbone = s.backbone()?;
    for (i, chunk_eps) in eps.chunks(CHUNK_EPISODES).enumerate() {
        let ids: Vec<String> = chunk_eps.iter().map(|e| e.id.to_string()).collect();
        if let Some(c) = done.get(i) {
            if c.episodes != ids || c.base.len() != ids.len() || c.variant.len() != ids.len() {
                bail!(
                    "checkpoint line {}, field `episodes`: not the episodes of chunk {i}: {p}",
                    i + 2
                );
            }
            continue;
        }
        let rec = Recorder::new(backbone);
        let recorded: &dyn Backbone = if a.record_backbone.is_some() {
            &rec
        } else {
            backbone
        };
        let (base, runs) = if variant == Variant::Base {
            // The variant is the base: one flight serves both.
            let base = s.run(chunk_eps, &request(Variant::Base, recorded), &tick)?;
            (base.clone(), base)
        } else {
            let base = s.run(chunk_eps, &request(Variant::Base, backbone), &tick)?;
            (base, s.run(chunk_eps, &request(variant, recorded), &tick)?)
        };
        let records = rec.into_records();
        let chunk = Chunk {
            chunk: i,
            episodes: ids,
            base: base.into_iter().map(|(_, r)| r).collect(),
            variant: runs.into_iter().map(|(_, r)| r).collect(),
            backbone: records,
        };
        append(&mut file, &chunk, path)?;
        done.push(chunk);
    }
    pb.finish_and_clear();
    let mut pair = Pair {
        base: Vec::with_capacity(eps.len()),
        variant: Vec::with_capacity(eps.len()),
        backbone: Vec::new(),
    };
    for (c, chunk_eps) in done.into_iter().zip(eps.chunks(CHUNK_EPISODES)) {
        let ids = chunk_eps.iter().map(|e| e.id.clone());
        pair.base.extend(ids.clone().zip(c.base));
        pair.variant.extend(ids.zip(c.variant));
        pair.backbone.extend(c.backbone);
    }
    // The recorder sorts by key; across chunks, sort again to match an uninterrupted run.
    pair.backbone.sort_by(|x, y| x.key.cmp(&y.key));
    Ok(pair)
}

/// Removes the journal once the outputs are written.
pub fn finish(path: &Path) -> anyhow::Result<()> {
    std::fs::remove_file(path)
        .with_context(|| format!("cannot remove the finished checkpoint {}", path.display()))
}
