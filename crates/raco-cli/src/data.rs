//! Opening the dataset a command works on: a directory, or the embedded generator in memory.

use lguvi_core::loader::{BadRecordPolicy, LoadOptions, load_dataset};
use lguvi_core::model::{Dataset, Split};
use lguvi_core::source::{DirSource, paths};
use lguvi_core::synth::{SynthConfig, generate};

use crate::DataArgs;

pub fn open(args: &DataArgs) -> anyhow::Result<Dataset> {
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
    let ds = match &args.data {
        Some(dir) => {
            if !dir.is_dir() {
                anyhow::bail!("dataset directory does not exist: {}", dir.display());
            }
            // Real downloads may hold only some splits: load the split files that exist.
            let present: Vec<Split> = Split::ALL
                .into_iter()
                .filter(|s| dir.join(paths::split_file(*s)).is_file())
                .collect();
            if present.is_empty() {
                anyhow::bail!(
                    "no split file (citynav/citynav_{{split}}.json) in the dataset: {}",
                    dir.display()
                );
            }
            load_dataset(
                &DirSource::new(dir),
                &LoadOptions {
                    splits: present,
                    ..opts
                },
            )?
        }
        None => {
            let cfg = SynthConfig {
                seed: args.embedded_seed,
                scale: args.embedded_scale,
            };
            let src = generate(&cfg)?;
            eprintln!(
                "using the embedded dataset ({}); pass --data DIR for real CityNav data",
                src.label
            );
            load_dataset(&src, &opts)?
        }
    };
    for issue in ds
        .object_issues
        .iter()
        .chain(ds.splits.values().flat_map(|s| s.issues.iter()))
    {
        eprintln!("skipped bad record: {issue}");
    }
    Ok(ds)
}
