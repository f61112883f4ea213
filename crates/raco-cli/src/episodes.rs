//! Per-episode work on `score` and `eval`: `--episodes FILE|ID,...` and `--limit N` select the
//! episodes of the split that are scored (and flown), and `--format csv` prints the
//! per-episode rows.
//!
//! An episode id is CityNav's tuple repr, `('birmingham_block_5', 1, 1)`, as in every result
//! file. `--episodes` takes a file (one id per line; blank lines and `#` comments skipped; a
//! JSON line is read for its `episode_id`, so a trajectory or `eval --runs` file selects its
//! own episodes, and its provenance header line is skipped) or, when no such file exists, the
//! ids themselves separated by commas (commas inside an id's parentheses belong to the id).
//! The selection keeps the dataset's order; `--limit N` then keeps the first N. An id that is
//! not an episode of the split is an error naming it (and the file's line).

use std::collections::BTreeSet;
use std::path::Path;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;

use lguvi_core::model::{Dataset, EpisodeId, Split};
use lguvi_core::score::ScoreFile;

/// The options that select episodes.
#[derive(Args, Debug, Clone, Default)]
pub struct SelectArgs {
    /// Only these episodes of the split: a file with one episode id per line (or JSON lines with
    /// `episode_id`), or the ids separated by commas, e.g. "('birmingham_block_5', 1, 1)".
    #[arg(long, value_name = "FILE|ID,...")]
    pub episodes: Option<String>,
    /// Only the first N episodes of the split (of the --episodes selection, if given), in the
    /// dataset's order.
    #[arg(long, value_name = "N")]
    pub limit: Option<usize>,
}

/// How `score` and `eval` print their results on stdout.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum RowsFormat {
    /// Aligned text tables for people.
    #[default]
    Table,
    /// The result file's JSON (with its provenance), for machines.
    Json,
    /// One CSV row per scored episode (and method), with a header line.
    Csv,
}

/// What was selected, recorded in the result's `meta.selection`.
#[derive(Debug, Clone, Serialize)]
pub struct Selection {
    /// `--episodes` as given (a file name or the list), when given.
    pub episodes: Option<String>,
    /// The number of distinct ids `--episodes` named.
    pub episodes_named: Option<usize>,
    pub limit: Option<usize>,
    /// Episodes kept, of the split's episodes.
    pub selected: usize,
    pub of: usize,
    /// The split's episodes that were left out (not serialised).
    #[serde(skip)]
    pub dropped: BTreeSet<EpisodeId>,
}

/// One id as written somewhere (`where_` names the place for errors).
struct Named {
    id: EpisodeId,
    place: String,
}

fn parse_id(text: &str, place: &str) -> anyhow::Result<EpisodeId> {
    EpisodeId::parse_tuple_repr(text).with_context(|| {
        format!(
            "--episodes {place}: not an episode id (the tuple repr, e.g. ('birmingham_block_5', 1, 1)): {}",
            text.trim()
        )
    })
}

/// Splits a command-line list at the commas outside parentheses.
fn split_list(list: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let (mut depth, mut start) = (0i32, 0);
    for (i, c) in list.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' if depth == 0 => {
                out.push(&list[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    out.push(&list[start..]);
    out.into_iter().filter(|s| !s.trim().is_empty()).collect()
}

fn read_file(path: &Path) -> anyhow::Result<Vec<Named>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--episodes: cannot read {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let place = format!("{} line {}", path.display(), i + 1);
        let id = if t.starts_with('{') {
            let v: serde_json::Value = serde_json::from_str(t)
                .map_err(|e| anyhow::anyhow!("--episodes {place}: not JSON ({e})"))?;
            match v.get("episode_id") {
                Some(serde_json::Value::String(s)) => parse_id(s, &place)?,
                Some(_) => bail!("--episodes {place}, field `episode_id`: not a string"),
                None if v.get("provenance").is_some() => continue,
                None => bail!("--episodes {place}: a JSON line without `episode_id`"),
            }
        } else {
            parse_id(t, &place)?
        };
        out.push(Named { id, place });
    }
    if out.is_empty() {
        bail!("--episodes {}: names no episode", path.display());
    }
    Ok(out)
}

fn named(spec: &str) -> anyhow::Result<Vec<Named>> {
    let path = Path::new(spec);
    if path.is_file() {
        return read_file(path);
    }
    if !spec.contains('(') {
        bail!(
            "--episodes: no such file, and not a list of episode ids like ('birmingham_block_5', 1, 1): {spec}"
        );
    }
    split_list(spec)
        .into_iter()
        .map(|t| {
            Ok(Named {
                id: parse_id(t, "list")?,
                place: "list".to_string(),
            })
        })
        .collect()
}

/// Keeps the selected episodes of `split` in `ds` (in their order); `None` without
/// `--episodes` and `--limit` (the dataset is untouched).
pub fn apply(ds: &mut Dataset, split: Split, a: &SelectArgs) -> anyhow::Result<Option<Selection>> {
    if a.episodes.is_none() && a.limit.is_none() {
        return Ok(None);
    }
    if a.limit == Some(0) {
        bail!("--limit must be at least 1");
    }
    let sd = ds
        .splits
        .get_mut(&split)
        .with_context(|| format!("split {split} is not loaded"))?;
    let of = sd.episodes.len();
    let wanted: Option<BTreeSet<EpisodeId>> = match &a.episodes {
        None => None,
        Some(spec) => {
            let list = named(spec)?;
            let present: BTreeSet<&EpisodeId> = sd.episodes.iter().map(|e| &e.id).collect();
            if let Some(n) = list.iter().find(|n| !present.contains(&n.id)) {
                bail!(
                    "--episodes {}: episode {} is not in {split} ({of} episodes)",
                    n.place,
                    n.id
                );
            }
            Some(list.into_iter().map(|n| n.id).collect())
        }
    };
    let mut kept = 0usize;
    let mut dropped = BTreeSet::new();
    sd.episodes.retain(|e| {
        let keep =
            wanted.as_ref().is_none_or(|w| w.contains(&e.id)) && a.limit.is_none_or(|l| kept < l);
        if keep {
            kept += 1;
        } else {
            dropped.insert(e.id.clone());
        }
        keep
    });
    log::info!("selected {kept} of {of} episodes of {split}");
    Ok(Some(Selection {
        episodes: a.episodes.clone(),
        episodes_named: wanted.as_ref().map(BTreeSet::len),
        limit: a.limit,
        selected: kept,
        of,
        dropped,
    }))
}

fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    use serde_json::Value;
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten(&format!("{prefix}.{i}"), x, out);
            }
        }
        Value::Null => out.push((prefix.to_string(), String::new())),
        Value::String(s) => out.push((prefix.to_string(), s.clone())),
        Value::Bool(b) => out.push((prefix.to_string(), b.to_string())),
        Value::Number(n) => out.push((prefix.to_string(), n.to_string())),
    }
}

/// A CSV field, quoted when it holds a comma, a quote or a line break (RFC 4180).
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The per-episode rows of the score files as CSV: `method`, `episode_id`, then every field of
/// the per-episode records (nested ones as `final_xyz.0`, absent values empty).
pub fn csv(files: &[(&str, &ScoreFile)]) -> anyhow::Result<String> {
    let mut rows = Vec::new();
    let mut header: Vec<String> = vec!["method".into(), "episode_id".into()];
    for (method, f) in files {
        for e in &f.episodes {
            let mut cells = Vec::new();
            flatten(
                "",
                &serde_json::to_value(e).context("serialising an episode")?,
                &mut cells,
            );
            for (k, _) in &cells {
                if !header.contains(k) {
                    header.push(k.clone());
                }
            }
            rows.push((*method, cells));
        }
    }
    let mut out = String::new();
    out.push_str(
        &header
            .iter()
            .map(|h| field(h))
            .collect::<Vec<_>>()
            .join(","),
    );
    out.push('\n');
    for (method, cells) in rows {
        let line: Vec<String> = header
            .iter()
            .map(|h| {
                if h == "method" {
                    return field(method);
                }
                cells
                    .iter()
                    .find(|(k, _)| k == h)
                    .map_or(String::new(), |(_, v)| field(v))
            })
            .collect();
        out.push_str(&line.join(","));
        out.push('\n');
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_list_splits_at_commas_outside_parentheses() {
        assert_eq!(
            split_list("('a', 1, 1),('b', 2, 3), "),
            vec!["('a', 1, 1)", "('b', 2, 3)"]
        );
    }

    #[test]
    fn csv_fields_with_commas_or_quotes_are_quoted() {
        assert_eq!(field("plain"), "plain");
        assert_eq!(field("('a', 1, 1)"), "\"('a', 1, 1)\"");
        assert_eq!(field("say \"x\""), "\"say \"\"x\"\"\"");
    }

    #[test]
    fn nested_values_flatten_to_dotted_columns() {
        let v = serde_json::json!({"a": 1, "b": [1.5, 2], "c": null, "d": {"e": true}});
        let mut out = Vec::new();
        flatten("", &v, &mut out);
        let keys: Vec<&str> = out.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, vec!["a", "b.0", "b.1", "c", "d.e"]);
        assert_eq!(out[1].1, "1.5");
        assert_eq!(out[3].1, "");
    }
}
