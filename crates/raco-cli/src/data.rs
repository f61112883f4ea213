//! Opening the dataset a command works on: a directory, or the embedded generator in memory.

use lguvi_core::loader::{BadRecordPolicy, LoadOptions, load_dataset};
use lguvi_core::model::{Dataset, Split, SplitEpisodes};
use lguvi_core::source::{DirSource, FileSource, paths};
use lguvi_core::synth::{SynthConfig, generate};

use crate::args::DataArgs;

pub fn open(args: &DataArgs) -> anyhow::Result<Dataset> {
    open_with_source(args, None).map(|(d, _)| d)
}

/// The dataset with only `split`'s episodes parsed, for a command that works on that split
/// alone (`eval`, `score`): the other split files present are read and hashed, so that the data
/// hash is the whole dataset's, as [`open`] gives it, but neither parsed nor validated.
pub fn open_split(args: &DataArgs, split: Split) -> anyhow::Result<Dataset> {
    open_with_source(args, Some(split)).map(|(d, _)| d)
}

/// The dataset and the files it came from (the runtime reads the appearance file from them);
/// with only `only`'s episodes parsed when it names a split ([`open_split`]).
pub fn open_with_source(
    args: &DataArgs,
    only: Option<Split>,
) -> anyhow::Result<(Dataset, Box<dyn FileSource>)> {
    open_with_source_beside(args, only, |_| ()).map(|(d, src, ())| (d, src))
}

/// [`open_with_source`], with `beside` run on the same files while the dataset is parsed (the
/// runtime's reads of the `lguvi_synth` files, which the parse does not need). The dataset's
/// error is returned first; what `beside` returns, errors included, is the caller's.
pub fn open_with_source_beside<T: Send>(
    args: &DataArgs,
    only: Option<Split>,
    beside: impl FnOnce(&dyn FileSource) -> T + Send,
) -> anyhow::Result<(Dataset, Box<dyn FileSource>, T)> {
    let opts = LoadOptions {
        on_bad_record: if args.skip_bad_records {
            BadRecordPolicy::Skip
        } else {
            BadRecordPolicy::Refuse
        },
        marker_filter: !args.no_marker_filter,
        legacy_instruction: args.legacy_instruction,
        ..LoadOptions::default()
    };
    // The files, and the splits among them that exist.
    let (src, present): (Box<dyn FileSource>, Vec<Split>) = match &args.data {
        Some(dir) => {
            // The embedded dataset's options have defaults, so clap cannot tell them apart
            // from absent ones; a value other than the default beside --data was silently
            // unused (and --show-config's files, which list the defaults, must still load).
            if args.embedded_seed != lguvi_core::synth::DEFAULT_SEED
                || args.embedded_scale.to_bits() != lguvi_core::synth::DEFAULT_SCALE.to_bits()
            {
                anyhow::bail!(
                    "--embedded-seed and --embedded-scale describe the embedded dataset and are not used with --data; drop them: {}",
                    dir.display()
                );
            }
            if !dir.is_dir() {
                anyhow::bail!("dataset directory does not exist: {}", dir.display());
            }
            // Real downloads may hold only some splits: load the split files that exist.
            let present: Vec<Split> = Split::ALL
                .into_iter()
                // `exists`, not `is_file`: a split file that is a FIFO or a device is refused
                // by the reader, not silently taken for a missing split.
                .filter(|s| dir.join(paths::split_file(*s)).exists())
                .collect();
            if present.is_empty() {
                anyhow::bail!(
                    "no split file (citynav/citynav_{{split}}.json) in the dataset: {}",
                    dir.display()
                );
            }
            log::debug!("reading the dataset from {}", dir.display());
            (Box::new(DirSource::new(dir)), present)
        }
        None => {
            let cfg = SynthConfig {
                seed: args.embedded_seed,
                scale: args.embedded_scale,
            };
            let src = generate(&cfg)?;
            log::info!(
                "using the embedded dataset ({}); pass --data DIR for real CityNav data",
                src.label
            );
            (Box::new(src), Split::ALL.to_vec())
        }
    };
    // Which of the splits present are parsed, and which are only hashed.
    let (splits, hash_only): (Vec<Split>, Vec<Split>) = match only {
        Some(split) => present.into_iter().partition(|s| *s == split),
        None => (present, Vec::new()),
    };
    let load = LoadOptions {
        splits,
        hash_only,
        ..opts
    };
    let (ds, alongside) = rayon::join(
        || load_dataset(src.as_ref(), &load),
        || beside(src.as_ref()),
    );
    let ds = ds?;
    for issue in ds
        .object_issues
        .iter()
        .chain(ds.splits.values().flat_map(|s| s.issues.iter()))
    {
        log::warn!("skipped bad record: {issue}");
    }
    Ok((ds, src, alongside))
}

/// How to name a split's file in messages.
fn split_file_label(args: &DataArgs, split: Split) -> String {
    match &args.data {
        Some(dir) => dir.join(paths::split_file(split)).display().to_string(),
        None => format!("embedded:{}", paths::split_file(split)),
    }
}

/// The episodes of `split`, refusing a split the dataset does not have or that has no episode
/// left to evaluate (every record skipped or marker-filtered): means over zero episodes are NaN.
pub fn split_episodes<'d>(
    ds: &'d Dataset,
    split: Split,
    args: &DataArgs,
) -> anyhow::Result<&'d SplitEpisodes> {
    let file = split_file_label(args, split);
    let Some(sd) = ds.splits.get(&split) else {
        anyhow::bail!("split {split} is not in the dataset (no such split file): {file}");
    };
    if sd.episodes.is_empty() {
        anyhow::bail!(
            "split {split} has no episodes to evaluate ({} records read, {} marker-filtered, {} bad records skipped): {file}",
            sd.records_read,
            sd.marker_filtered,
            sd.issues.len()
        );
    }
    Ok(sd)
}
