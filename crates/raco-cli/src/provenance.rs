//! What produced a result file: the `provenance` object every result file carries.
//!
//! Fields: `tool`, `version` (the crate version), `git_revision` and `git_dirty` (from
//! `build.rs`: the commit the binary was built from, `unknown` / `null` without git), `command`
//! (the subcommand), `config_hash` (sha256 of the canonical effective configuration that
//! `--show-config` prints, see [`crate::config`]), `seeds` (every seed option of the run plus
//! the fixed seeds a command uses internally) and `data_hash` (the dataset's content hash; for
//! `compare`, the hash of the two result files compared).
//!
//! The thread count is in none of them: results are byte-identical at any `--threads`, so a
//! result file does not say how many threads made it. The reproduce cache key does not use the
//! git revision either (every commit would invalidate the cache); it hashes the crate version,
//! the binary's sources (`build.rs`), the data, the bundle manifest and every setting a run
//! depends on.

use std::collections::BTreeMap;
use std::sync::OnceLock;

use serde::Serialize;

/// The commit the binary was built from, or `unknown`.
pub const GIT_REVISION: &str = env!("RACO_GIT_REVISION");
const GIT_DIRTY: &str = env!("RACO_GIT_DIRTY");

/// The run's command and configuration, set once by `main` after the arguments are resolved.
#[derive(Debug, Clone, Default)]
pub struct RunContext {
    pub command: String,
    pub config_hash: String,
    pub seeds: BTreeMap<String, u64>,
}

static CONTEXT: OnceLock<RunContext> = OnceLock::new();

pub fn set_context(c: RunContext) {
    let _ = CONTEXT.set(c);
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Provenance {
    pub tool: &'static str,
    pub version: &'static str,
    pub git_revision: &'static str,
    pub git_dirty: Option<bool>,
    pub command: String,
    pub config_hash: String,
    pub seeds: BTreeMap<String, u64>,
    pub data_hash: Option<String>,
}

/// The provenance of a result of this run; `extra_seeds` are seeds a command fixes itself
/// (they are not options, but they are used).
pub fn provenance(data_hash: Option<&str>, extra_seeds: &[(&str, u64)]) -> Provenance {
    let c = CONTEXT.get().cloned().unwrap_or_default();
    let mut seeds = c.seeds;
    for (k, v) in extra_seeds {
        seeds.insert((*k).to_string(), *v);
    }
    Provenance {
        tool: "raco-cli",
        version: env!("CARGO_PKG_VERSION"),
        git_revision: GIT_REVISION,
        git_dirty: match GIT_DIRTY {
            "true" => Some(true),
            "false" => Some(false),
            _ => None,
        },
        command: c.command,
        config_hash: c.config_hash,
        seeds,
        data_hash: data_hash.map(str::to_string),
    }
}

/// A result with its provenance first: `{"provenance": {...}, ...the result's fields}`.
#[derive(Serialize)]
pub struct Stamped<'a, T: Serialize> {
    pub provenance: Provenance,
    #[serde(flatten)]
    pub result: &'a T,
}

pub fn stamp<T: Serialize>(provenance: Provenance, result: &T) -> Stamped<'_, T> {
    Stamped { provenance, result }
}

/// The header line of a JSONL result file (`eval --runs`): the trajectory loader skips it.
pub fn jsonl_header(p: &Provenance) -> serde_json::Result<Vec<u8>> {
    let mut line = serde_json::to_vec(&serde_json::json!({ "provenance": p }))?;
    line.push(b'\n');
    Ok(line)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamped_results_put_provenance_first_and_keep_their_fields() {
        let p = provenance(Some("abc"), &[("random_seed", 0)]);
        let v = serde_json::to_string(&stamp(p, &serde_json::json!({"meta": 1}))).unwrap();
        assert!(
            v.starts_with("{\"provenance\":{\"tool\":\"raco-cli\""),
            "{v}"
        );
        assert!(v.contains("\"data_hash\":\"abc\"") && v.contains("\"random_seed\":0"));
        assert!(v.ends_with(",\"meta\":1}"), "{v}");
        assert!(!GIT_REVISION.is_empty());
    }
}
