//! The real CityNav / CityRefer layout (SPEC §2.1) → a validated [`Dataset`].
//!
//! Files are split into records with [`crate::jsonscan`] (so invalid UTF-8 or a Python `NaN`
//! in one record never rejects the whole file), each record is parsed and validated on its own,
//! in parallel with rayon, and the results are collected in file order: issues, episodes and
//! the error returned under [`BadRecordPolicy::Refuse`] are the same at any thread count.
//!
//! - `objects.json` is required; its bad records go to [`Dataset::object_issues`] and the object
//!   is dropped (episodes pointing at it then fail with "object id N not in objects.json").
//! - `processed_descriptions.json` is optional; its bad entries also go to `object_issues`.
//! - A split file is required only when its split is requested in [`LoadOptions::splits`] or
//!   [`LoadOptions::hash_only`]; the data hash covers both, in split order, and only the first
//!   are parsed.

mod episodes;
mod fast;
mod objects;
mod raw;
mod records;

use std::collections::{BTreeMap, BTreeSet};

use rayon::prelude::*;

use crate::model::{Dataset, RecordIssue, Split};
use crate::source::{FileSource, paths};
use records::FileData;
pub use records::{BadRecordPolicy, LoadError, LoadOptions};

/// One issue as the one-line message [`LoadError::BadRecord`] prints:
/// ``record 17 (`('birmingham_block_1', 3, 0)`), field `trajectory[4][1]`: reason: file``
/// (the `Display` of [`RecordIssue`]).
pub fn issue_line(issue: &RecordIssue) -> String {
    issue.to_string()
}

/// Reads the layout and validates every record. See the module docs for the rules.
pub fn load_dataset(src: &dyn FileSource, opts: &LoadOptions) -> Result<Dataset, LoadError> {
    let objects = read(src, paths::OBJECTS)?.ok_or_else(|| LoadError::MissingFile {
        file: src.display(paths::OBJECTS),
    })?;
    let processed = read(src, paths::PROCESSED_DESCRIPTIONS)?;
    let wanted: BTreeSet<Split> = opts.splits.iter().copied().collect();
    let mut split_files: Vec<(Split, FileData)> = Vec::with_capacity(wanted.len());
    for &split in &wanted {
        let rel = split_rel(split);
        let file = read(src, rel)?.ok_or_else(|| LoadError::MissingFile {
            file: src.display(rel),
        })?;
        split_files.push((split, file));
    }
    // Every split file, loaded or hash-only, in split order: the order the hash reads them in.
    let hashed: BTreeSet<Split> = wanted.iter().chain(&opts.hash_only).copied().collect();
    let hash = || -> Result<String, LoadError> {
        let mut h = crate::hash::Sha256Hex::new();
        hash_file(&mut h, &objects);
        if let Some(p) = &processed {
            hash_file(&mut h, p);
        }
        for split in &hashed {
            match split_files.iter().find(|(s, _)| s == split) {
                Some((_, f)) => hash_file(&mut h, f),
                // A hash-only file is streamed into the hash (a directory's, 1 MB at a time),
                // beside the parse; it is never held whole.
                None => {
                    let rel = split_rel(*split);
                    hash_name(&mut h, rel);
                    let found = src.hash_into(rel, &mut h).map_err(|error| LoadError::Io {
                        file: src.display(rel),
                        error,
                    })?;
                    if !found {
                        return Err(LoadError::MissingFile {
                            file: src.display(rel),
                        });
                    }
                }
            }
        }
        Ok(h.finish())
    };
    let (data_hash, parsed) = rayon::join(hash, || {
        parse_all(&objects, processed.as_ref(), &split_files, opts)
    });
    // A hash-only file that cannot be read is reported before any record of the parse.
    let data_hash = data_hash?;
    let mut ds = parsed?;
    ds.data_hash = data_hash;
    ds.source = src.describe();
    Ok(ds)
}

fn parse_all(
    objects: &FileData,
    processed: Option<&FileData>,
    split_files: &[(Split, FileData)],
    opts: &LoadOptions,
) -> Result<Dataset, LoadError> {
    // The split files are split into records beside the objects (the scan needs no scene);
    // errors are still returned in file order: objects, descriptions, then each split.
    let (cityrefer, scans) = rayon::join(
        || -> Result<_, LoadError> {
            let objs = objects::load_objects(objects, opts.on_bad_record)?;
            let processed = match processed {
                Some(f) => Some(objects::load_processed(f, opts.on_bad_record)?),
                None => None,
            };
            Ok((objs, processed))
        },
        || {
            split_files
                .par_iter()
                .map(|(_, file)| episodes::scan_split(file))
                .collect::<Vec<_>>()
        },
    );
    let (objs, processed) = cityrefer?;
    let mut object_issues = objs.issues;
    let processed_descriptions = processed.map(|pd| {
        object_issues.extend(pd.issues);
        pd.entries
    });
    let mut splits = BTreeMap::new();
    for ((split, file), ranges) in split_files.iter().zip(scans) {
        let eps = episodes::load_split(file, ranges?, *split, &objs.scenes, opts)?;
        splits.insert(*split, eps);
    }
    Ok(Dataset {
        scenes: objs.scenes,
        splits,
        processed_descriptions,
        data_hash: String::new(),
        source: String::new(),
        object_issues,
    })
}

/// The relative path of a split file (the four names, as `'static`).
fn split_rel(split: Split) -> &'static str {
    match split {
        Split::TrainSeen => "citynav/citynav_train_seen.json",
        Split::ValSeen => "citynav/citynav_val_seen.json",
        Split::ValUnseen => "citynav/citynav_val_unseen.json",
        Split::TestUnseen => "citynav/citynav_test_unseen.json",
    }
}

fn read(src: &dyn FileSource, rel: &'static str) -> Result<Option<FileData>, LoadError> {
    match src.read(rel) {
        Ok(Some(bytes)) => Ok(Some(FileData {
            rel,
            display: src.display(rel),
            bytes,
        })),
        Ok(None) => Ok(None),
        Err(error) => Err(LoadError::Io {
            file: src.display(rel),
            error,
        }),
    }
}

/// The data hash is sha256 over each file's relative path, a 0 byte and its contents: objects,
/// processed descriptions, then the split files in split order.
fn hash_file(h: &mut crate::hash::Sha256Hex, f: &FileData) {
    hash_name(h, f.rel);
    h.update(&f.bytes);
}

/// What precedes a file's contents in the data hash: its relative path and a 0 byte.
fn hash_name(h: &mut crate::hash::Sha256Hex, rel: &str) {
    h.update(rel.as_bytes());
    h.update(&[0u8]);
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::records::NOT_FINITE_COORD;
    use super::*;

    #[test]
    fn issue_message_format() {
        let i = RecordIssue {
            file: "/data/citynav/citynav_val_seen.json".into(),
            index: 17,
            key: Some("('birmingham_block_1', 3, 0)".into()),
            field: "trajectory[4][1]".into(),
            reason: NOT_FINITE_COORD.into(),
        };
        let line = issue_line(&i);
        assert_eq!(LoadError::BadRecord(Box::new(i)).to_string(), line);
        assert_eq!(
            line,
            "record 17 (`('birmingham_block_1', 3, 0)`), field `trajectory[4][1]`: coordinate \
             is not a finite number: /data/citynav/citynav_val_seen.json"
        );
    }

    #[test]
    fn split_paths_match_the_layout() {
        for s in Split::ALL {
            assert_eq!(split_rel(s), paths::split_file(s));
        }
    }
}
