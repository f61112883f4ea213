//! The subcommands.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use serde::Serialize;

use lguvi_core::lguvi::{
    BuildConfig, PreparedScenes, RECORDS_PER_PART, build_split, contour_report, write_jsonl,
};
use lguvi_core::metrics::{Association, Profile};
use lguvi_core::model::{Dataset, Split};
use lguvi_core::score::{ScoreFile, ScoreOptions, score_split};
use lguvi_core::source::write_atomic_stream;
use lguvi_core::stats::{Bootstrap, paired};
use lguvi_core::summary::{split_stats, table1};
use lguvi_core::synth::{SynthConfig, write_to_dir};
use lguvi_core::trajectories::{load_trajectories_from, teacher};

use crate::args::{BuildArgs, DataArgs, Format, build_config};
use crate::episodes::{RowsFormat, SelectArgs};
use crate::paths::Plan;
use crate::provenance::{provenance, stamp};
use crate::{data, table};

fn parse_split(s: &str) -> Result<Split, String> {
    Split::parse(s).ok_or_else(|| {
        format!("unknown split `{s}` (train_seen, val_seen, val_unseen, test_unseen)")
    })
}

pub fn parse_association(s: &str) -> Result<Association, String> {
    Association::parse(s).ok_or_else(|| format!("unknown association `{s}` (claim, rule)"))
}

fn parse_profile(s: &str) -> Result<Profile, String> {
    Profile::parse(s).ok_or_else(|| {
        format!("unknown profile `{s}` (hett_2d, citynav_mgp, citynav_vlnce, diagnostic_3d)")
    })
}

/// Warns about the episodes a profile dropped and the goals whose two sources disagree.
pub fn warn_profile_counts(f: &ScoreFile) {
    let m = &f.meta;
    if m.profile_filtered > 0 {
        log::warn!(
            "{} episodes of {} not scored: profile {} drops episodes whose teacher rollout has more than {} steps",
            m.profile_filtered,
            m.split,
            m.profile.as_str(),
            m.profile.teacher_step_limit().unwrap_or(0)
        );
    }
    if m.goal_position_mismatches > 0 {
        log::warn!(
            "{} of {} episodes of {}: the record's target position is more than {} m from the object's position; the metrics use the object's position",
            m.goal_position_mismatches,
            m.episodes_evaluated,
            m.split,
            lguvi_core::score::GOAL_MISMATCH_WARN_M
        );
    }
}

/// The most bootstrap resamples a run takes: more change no reported digit and only cost time.
pub const MAX_BOOTSTRAP: usize = 100_000;

/// `--bootstrap N`: 1 ≤ N ≤ [`MAX_BOOTSTRAP`] (0 used to be read as 1 without a word).
pub fn parse_bootstrap(s: &str) -> Result<usize, String> {
    let n: usize = s
        .parse()
        .map_err(|_| format!("`{s}` is not a whole number of resamples"))?;
    if !(1..=MAX_BOOTSTRAP).contains(&n) {
        return Err(format!(
            "{n} resamples: give 1 to {MAX_BOOTSTRAP} (the intervals need at least one)"
        ));
    }
    Ok(n)
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    use std::io::Write as _;
    // Serialised straight into the temporary file (an eval's JSON is about 20 MB), in 1 MiB
    // writes; a serialisation error is told apart from a write error. Unlike a whole buffer
    // serialised first, the destination is opened (its folder made) before serialising, so a
    // path error is reported before a serialisation error; none of the types written here
    // can fail to serialise (string keys only).
    let mut serialising = None;
    let written = write_atomic_stream(path, |w| {
        let mut out = std::io::BufWriter::with_capacity(1 << 20, w);
        if let Err(e) = serde_json::to_writer_pretty(&mut out, value) {
            if e.is_io() {
                return Err(e.into());
            }
            // The buffered part is dropped unwritten: a device gets nothing more.
            drop(out.into_parts());
            let message = e.to_string();
            serialising = Some(e);
            return Err(std::io::Error::other(message));
        }
        out.write_all(b"\n")?;
        out.flush()
    });
    if let Some(e) = serialising {
        return Err(anyhow::Error::new(e).context("serialising results"));
    }
    written.with_context(|| format!("cannot write {}", path.display()))?;
    log::debug!("wrote {}", path.display());
    Ok(())
}

/// `--format json`: the result file's JSON on stdout.
pub fn print_json<T: Serialize>(value: &T) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value).context("serialising results")?;
    outln!("{text}")?;
    Ok(())
}

pub fn synth(out: &Path, seed: u64, scale: f64, force: bool) -> anyhow::Result<()> {
    crate::paths::check_synth_out(out, force)?;
    let src = write_to_dir(&SynthConfig { seed, scale }, out)?;
    let total: usize = src.files.values().map(Vec::len).sum();
    outln!(
        "wrote {} files ({:.1} MB) of {} to {}",
        src.files.len(),
        total as f64 / 1e6,
        src.label,
        out.display()
    )?;
    Ok(())
}

#[derive(Serialize)]
struct Meta<'a> {
    tool: &'static str,
    version: &'static str,
    data: &'a str,
    data_hash: &'a str,
    build: BuildConfig,
}

#[derive(Serialize)]
struct SplitAccount {
    records_read: usize,
    marker_filtered: usize,
    bad_records_skipped: usize,
    episodes: usize,
}

fn accounts(ds: &Dataset) -> BTreeMap<String, SplitAccount> {
    ds.splits
        .iter()
        .map(|(s, d)| {
            (
                s.to_string(),
                SplitAccount {
                    records_read: d.records_read,
                    marker_filtered: d.marker_filtered,
                    bad_records_skipped: d.issues.len(),
                    episodes: d.episodes.len(),
                },
            )
        })
        .collect()
}

pub fn build(d: &DataArgs, b: &BuildArgs, out: &Path) -> anyhow::Result<()> {
    let mut plan = Plan::new();
    plan.dataset(d.data.as_deref());
    let names: Vec<String> = lguvi_core::model::Split::ALL
        .iter()
        .map(|s| format!("lguvi_{s}.jsonl"))
        .chain(["lguvi_build_report.json".to_string()])
        .collect();
    crate::paths::out_files(
        &mut plan,
        out,
        &names.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    plan.check()?;
    // Never dropped, as in `eval`: the process ends with the command.
    let ds = std::mem::ManuallyDrop::new(data::open(d)?);
    let cfg = build_config(b);
    let scenes = std::mem::ManuallyDrop::new(PreparedScenes::new(&ds));
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut stats = Vec::new();
    for (split, sd) in &ds.splits {
        let records = build_split(&scenes, &sd.episodes, &cfg, true)?;
        let path = out.join(format!("lguvi_{split}.jsonl"));
        write_atomic_stream(&path, |w| write_jsonl(w, &records, RECORDS_PER_PART))
            .with_context(|| format!("cannot write {}", path.display()))?;
        stats.push(split_stats(*split, &records));
    }
    let issues: Vec<_> = ds
        .object_issues
        .iter()
        .chain(ds.splits.values().flat_map(|s| s.issues.iter()))
        .collect();
    let report = serde_json::json!({
        "meta": Meta { tool: "raco-cli", version: env!("CARGO_PKG_VERSION"), data: &ds.source, data_hash: &ds.data_hash, build: cfg },
        "splits": accounts(&ds),
        "table1": stats,
        "contours": contour_report(&scenes),
        "bad_records": issues,
    });
    write_json(
        &out.join("lguvi_build_report.json"),
        &stamp(provenance(Some(&ds.data_hash), &[]), &report),
    )?;
    out!("{}", table1(&stats))?;
    let c = contour_report(&scenes);
    outln!(
        "contours: {} repaired (convex hull), {} replaced by the footprint box",
        c.repaired,
        c.fallback_box
    )?;
    outln!(
        "wrote {} split files and lguvi_build_report.json to {}",
        stats.len(),
        out.display()
    )?;
    Ok(())
}

pub fn stats(
    d: &DataArgs,
    b: &BuildArgs,
    json: Option<&Path>,
    format: Format,
) -> anyhow::Result<()> {
    Plan::new()
        .dataset(d.data.as_deref())
        .output_opt("--json", json)
        .check()?;
    let ds = data::open(d)?;
    let cfg = build_config(b);
    let scenes = PreparedScenes::new(&ds);
    let mut rows = Vec::new();
    for (split, sd) in &ds.splits {
        rows.push(split_stats(
            *split,
            &build_split(&scenes, &sd.episodes, &cfg, false)?,
        ));
    }
    let c = contour_report(&scenes);
    let v = serde_json::json!({
        "meta": Meta { tool: "raco-cli", version: env!("CARGO_PKG_VERSION"), data: &ds.source, data_hash: &ds.data_hash, build: cfg },
        "table1": rows, "splits": accounts(&ds), "contours": c,
    });
    let v = stamp(provenance(Some(&ds.data_hash), &[]), &v);
    if let Some(p) = json {
        write_json(p, &v)?;
    }
    if format == Format::Json {
        return print_json(&v);
    }
    out!("{}", table1(&rows))?;
    outln!(
        "\n{:<12} {:>12} {:>15} {:>14} {:>10}",
        "Split",
        "records read",
        "marker-filtered",
        "bad skipped",
        "evaluated"
    )?;
    for (s, a) in accounts(&ds) {
        outln!(
            "{:<12} {:>12} {:>15} {:>14} {:>10}",
            s,
            a.records_read,
            a.marker_filtered,
            a.bad_records_skipped,
            a.episodes
        )?;
    }
    outln!(
        "contours: {} repaired (convex hull), {} replaced by the footprint box",
        c.repaired,
        c.fallback_box
    )?;
    Ok(())
}

#[derive(Args, Debug)]
pub struct ScoreArgs {
    #[command(flatten)]
    data: DataArgs,
    #[command(flatten)]
    build: BuildArgs,
    /// train_seen, val_seen, val_unseen or test_unseen.
    #[arg(long, value_parser = parse_split)]
    split: Split,
    /// Native JSONL, CityNav/HETT result JSON (`trajectory_logs`) or an MCAP recording of
    /// `raco-cli eval --record`.
    #[arg(long, value_name = "FILE")]
    trajectories: Option<PathBuf>,
    /// Trajectory channel of an MCAP recording (default: the RACO variant's;
    /// `/trajectory/base` for the base run).
    #[arg(long, value_name = "TOPIC", requires = "trajectories")]
    mcap_topic: Option<String>,
    /// Name of the method in the result file; `teacher` without --trajectories scores the
    /// dataset's human flights.
    #[arg(long)]
    method: Option<String>,
    #[arg(long, default_value = "hett_2d", value_parser = parse_profile)]
    profile: Profile,
    /// How ô is found: `claim` (the method's predicted_object_id where it gives one, else the
    /// rule; the paper's protocol) or `rule` (the post-hoc same-type rule for every episode).
    #[arg(long, default_value = "claim", value_parser = parse_association)]
    association: Association,
    /// Write the result file (provenance, meta, aggregates, per-type, per-episode records).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// table, json (what --json writes) or csv (the per-episode rows), on stdout.
    #[arg(long, value_enum, default_value_t = RowsFormat::Table)]
    format: RowsFormat,
    #[command(flatten)]
    select: SelectArgs,
    /// Score the episodes that have a trajectory instead of refusing when some are missing.
    #[arg(long)]
    allow_missing: bool,
    /// Bootstrap resamples for the 95% intervals.
    #[arg(long, default_value_t = 1000, value_parser = parse_bootstrap)]
    bootstrap: usize,
    #[arg(long, default_value_t = 0)]
    bootstrap_seed: u64,
}

pub fn score(a: &ScoreArgs) -> anyhow::Result<()> {
    let mut plan = Plan::new();
    plan.dataset(a.data.data.as_deref());
    if let Some(t) = &a.trajectories {
        plan.input("--trajectories", t);
    }
    plan.output_opt("--json", a.json.as_deref()).check()?;
    // Never dropped, as in `eval`: the process ends with the command.
    // Only the split scored is parsed; the others are hashed into the data hash.
    let mut ds = std::mem::ManuallyDrop::new(data::open_split(&a.data, a.split)?);
    data::split_episodes(&ds, a.split, &a.data)?;
    let selection = crate::episodes::apply(&mut ds, a.split, &a.select)?;
    let sd = data::split_episodes(&ds, a.split, &a.data)?;
    let (mut trajs, method) = match (&a.trajectories, a.method.as_deref()) {
        (Some(p), m) => {
            let name = m.map(str::to_string).unwrap_or_else(|| {
                p.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "method".into())
            });
            (load_trajectories_from(p, a.mcap_topic.as_deref())?, name)
        }
        (None, Some("teacher")) => (teacher(&sd.episodes), "teacher".to_string()),
        (None, _) => {
            bail!("give --trajectories FILE, or --method teacher to score the human flights")
        }
    };
    let opts = ScoreOptions {
        profile: a.profile,
        build: build_config(&a.build),
        bootstrap: Bootstrap {
            samples: a.bootstrap,
            seed: a.bootstrap_seed,
        },
        allow_missing: a.allow_missing,
        association: a.association,
    };
    // Trajectories of the split's episodes left out by the selection are not "extra".
    if let Some(sel) = &selection {
        trajs.by_episode.retain(|id, _| !sel.dropped.contains(id));
    }
    let scenes = PreparedScenes::new(&ds);
    let mut result = score_split(&ds, &scenes, a.split, &trajs, &method, &opts)?;
    warn_profile_counts(&result);
    result.meta.selection = selection
        .map(|s| serde_json::to_value(s).context("serialising the selection"))
        .transpose()?;
    if result.meta.extra_trajectories > 0 {
        log::warn!(
            "{} trajectories are for episodes not in {} (ignored)",
            result.meta.extra_trajectories,
            a.split
        );
    }
    let stamped = stamp(provenance(Some(&ds.data_hash), &[]), &result);
    if let Some(p) = &a.json {
        write_json(p, &stamped)?;
    }
    match a.format {
        RowsFormat::Json => return print_json(&stamped),
        RowsFormat::Csv => {
            out!("{}", crate::episodes::csv(&[(&method, &result)])?)?;
            return Ok(());
        }
        RowsFormat::Table => {}
    }
    out!("{}", table::score_table(&result))?;
    Ok(())
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Result file of the reference run (A).
    a: PathBuf,
    /// Result file of the run compared with it (B).
    b: PathBuf,
    /// Write the deltas (provenance, meta, per-metric paired deltas) as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// table or json (stdout; json is what --json writes).
    #[arg(long, value_enum, default_value_t = Format::Table)]
    format: Format,
    #[arg(long, default_value_t = 1000, value_parser = parse_bootstrap)]
    bootstrap: usize,
    #[arg(long, default_value_t = 0)]
    bootstrap_seed: u64,
}

fn read_result(p: &Path) -> anyhow::Result<(ScoreFile, Vec<u8>)> {
    let bytes = lguvi_core::source::read_input(p, lguvi_core::source::InputKind::ResultFile)
        .with_context(|| format!("cannot read {}", p.display()))?;
    log::debug!("read {}", p.display());
    let f = serde_json::from_slice(&bytes)
        .map_err(|e| anyhow::anyhow!("not a raco-cli result file ({e}): {}", p.display()))?;
    Ok((f, bytes))
}

pub fn compare(c: &CompareArgs) -> anyhow::Result<()> {
    Plan::new()
        .input("compare input A", &c.a)
        .input("compare input B", &c.b)
        .output_opt("--json", c.json.as_deref())
        .check()?;
    let ((a, bytes_a), (b, bytes_b)) = (read_result(&c.a)?, read_result(&c.b)?);
    if a.meta.profile != b.meta.profile {
        bail!(
            "profiles differ: {} is {}, {} is {}",
            c.a.display(),
            a.meta.profile.as_str(),
            c.b.display(),
            b.meta.profile.as_str()
        );
    }
    if a.meta.association != b.meta.association {
        bail!(
            "association protocols differ: {} is scored by {}, {} by {} (score both with the same --association)",
            c.a.display(),
            a.meta.association.as_str(),
            c.b.display(),
            b.meta.association.as_str()
        );
    }
    if a.meta.split != b.meta.split
        || a.episodes.len() != b.episodes.len()
        || a.episodes
            .iter()
            .zip(&b.episodes)
            .any(|(x, y)| x.episode_id != y.episode_id)
    {
        let ids_b: std::collections::BTreeSet<_> =
            b.episodes.iter().map(|e| &e.episode_id).collect();
        let only_a = a
            .episodes
            .iter()
            .find(|e| !ids_b.contains(&e.episode_id))
            .map(|e| e.episode_id.to_string());
        bail!(
            "not the same episodes: A has {} on {}, B has {} on {}{}; a paired comparison needs both runs on the same episodes",
            a.episodes.len(),
            a.meta.split,
            b.episodes.len(),
            b.meta.split,
            only_a
                .map(|id| format!(" (first only in A: {id})"))
                .unwrap_or_default()
        );
    }
    let boot = Bootstrap {
        samples: c.bootstrap,
        seed: c.bootstrap_seed,
    };
    let rows = paired(&a.episodes, &b.episodes, boot);
    // The data of a comparison are the two result files.
    let data_hash = lguvi_core::hash::sha256_hex_parts(&[&bytes_a, &bytes_b]);
    let v = serde_json::json!({
            "meta": {"tool": "raco-cli", "version": env!("CARGO_PKG_VERSION"), "a": c.a.display().to_string(),
                     "b": c.b.display().to_string(), "a_method": a.meta.method, "b_method": b.meta.method,
                     "split": a.meta.split, "profile": a.meta.profile, "association": a.meta.association,
                     "episodes": a.episodes.len(), "bootstrap": boot},
            "deltas": rows,
    });
    let v = stamp(provenance(Some(&data_hash), &[]), &v);
    if let Some(p) = &c.json {
        write_json(p, &v)?;
    }
    if c.format == Format::Json {
        return print_json(&v);
    }
    out!(
        "{}",
        table::compare_table(&a.meta.method, &b.meta.method, a.episodes.len(), &rows)
    )?;
    Ok(())
}
