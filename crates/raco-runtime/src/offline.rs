//! Offline training tables: the runtime's own feature rows from frozen-backbone runs, joined
//! with labels built from ground truth *after* the runs (paper S1.2–S1.6). Nothing here is
//! reachable from the RACO modules: they never import this module, and it only reads finished
//! [`EpisodeRun`]s.
//!
//! Labels:
//! - pre-stage: S0 = base success (NE ≤ 20 m); C0 = some anchor's p(a) within 20 m of the
//!   target; teacher class keep (S0) / positive correction (¬S0 ∧ C0) / ambiguous (¬S0 ∧ ¬C0);
//!   y_pre = positive correction. Ranker rows: exact object (0), within 20 m (1), negative (2).
//! - boundary: y_B = NE_final > 25 m.
//! - terminal (rows per α of eligible episodes): rescue (0: failed, counterfactual within
//!   20 m), hurt (1: succeeded, counterfactual outside), no-rescue (2: failed and still
//!   failed), unneeded-safe (3: succeeded and still succeeded); y = rescue.
//! - selector: the index of the target among the boundary anchors, −1 when absent.
//!
//! Tables are written as `.npy` (little-endian f32 / i64, C order) with `tables.json` naming
//! the features, their schema hashes and the shapes.

use std::collections::BTreeMap;
use std::path::Path;

use lguvi_core::model::{Episode, EpisodeId, xy_distance_m};
use serde::Serialize;

use crate::runner::EpisodeRun;
use crate::stages::{BOUNDARY_GATE, PRE_GATE, PRE_RANKER, TERMINAL};

pub const SUCCESS_M: f64 = 20.0;
pub const BOUNDARY_LABEL_M: f64 = 25.0;

#[derive(Debug, Clone, Default)]
pub struct Table {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f32>,
}

#[derive(Debug, Clone, Default)]
pub struct Tables {
    pub episode_ids: Vec<String>,
    /// Per episode: base NE (m), S0, C0, teacher class, y_boundary.
    pub ne: Vec<f32>,
    pub s0: Vec<i64>,
    pub c0: Vec<i64>,
    pub teacher_class: Vec<i64>,
    pub y_boundary: Vec<i64>,
    pub pre_gate: Table,
    pub pre_ranker: Table,
    pub ranker_group: Vec<i64>,
    pub ranker_class: Vec<i64>,
    pub boundary_gate: Table,
    pub terminal: Table,
    pub terminal_group: Vec<i64>,
    pub terminal_outcome: Vec<i64>,
    /// [episodes, K, token] zero-padded; mask 1 for real anchors.
    pub selector_tokens: Vec<f32>,
    pub selector_mask: Vec<i64>,
    pub selector_target: Vec<i64>,
    pub selector_k: usize,
    pub selector_t: usize,
}

/// Why the tables could not be built or written. (No `source()`: the message already holds
/// the cause.)
#[derive(Debug, thiserror::Error)]
pub enum TablesError {
    #[error("episode {0} has no ground truth")]
    NoTruth(EpisodeId),
    #[error("episode {0} was run without feature logging")]
    NoFeatures(EpisodeId),
    #[error("episode {id}: {values} selector values for {anchors} anchors of {token_len}")]
    SelectorLength {
        id: EpisodeId,
        values: usize,
        anchors: usize,
        token_len: usize,
    },
    #[error("cannot create {dir}: {error}")]
    CreateDir { dir: String, error: std::io::Error },
    #[error("cannot write {file}: {error}")]
    Write { file: String, error: std::io::Error },
    #[error("{0}")]
    Json(serde_json::Error),
}

/// Builds the tables from runs that logged features, in the given order.
pub fn build_tables(
    runs: &[(EpisodeId, EpisodeRun)],
    truth: &BTreeMap<EpisodeId, &Episode>,
    token_len: usize,
) -> Result<Tables, TablesError> {
    let k_max = crate::anchors::MAX_ANCHORS;
    let mut t = Tables {
        selector_k: k_max,
        selector_t: token_len,
        ..Tables::default()
    };
    t.pre_gate.cols = PRE_GATE.len();
    t.pre_ranker.cols = PRE_RANKER.len();
    t.boundary_gate.cols = BOUNDARY_GATE.len();
    t.terminal.cols = TERMINAL.len();
    for (gi, (id, run)) in runs.iter().enumerate() {
        let ep = truth
            .get(id)
            .ok_or_else(|| TablesError::NoTruth(id.clone()))?;
        let log = run
            .features
            .as_ref()
            .ok_or_else(|| TablesError::NoFeatures(id.clone()))?;
        let target = [ep.target_position[0], ep.target_position[1]];
        let xt = run.trajectory.last().map_or(target, |p| [p[0], p[1]]);
        let ne = xy_distance_m(xt, target);
        let s0 = ne <= SUCCESS_M;
        let c0 = log
            .anchor_refs
            .iter()
            .any(|p| xy_distance_m(*p, target) <= SUCCESS_M);
        t.episode_ids.push(id.to_string());
        t.ne.push(ne as f32);
        t.s0.push(i64::from(s0));
        t.c0.push(i64::from(c0));
        t.teacher_class.push(if s0 {
            0
        } else if c0 {
            1
        } else {
            2
        });
        t.y_boundary.push(i64::from(ne > BOUNDARY_LABEL_M));
        t.pre_gate.data.extend_from_slice(&log.pre_gate);
        t.pre_gate.rows += 1;
        let n = log.anchor_ids.len();
        t.pre_ranker.data.extend_from_slice(&log.pre_ranker);
        t.pre_ranker.rows += n;
        let mut target_k = -1i64;
        for k in 0..n {
            t.ranker_group.push(gi as i64);
            let exact = log.anchor_ids[k] == ep.id.object_id;
            if exact {
                target_k = k as i64;
            }
            let within = xy_distance_m(log.anchor_refs[k], target) <= SUCCESS_M;
            t.ranker_class.push(if exact {
                0
            } else if within {
                1
            } else {
                2
            });
        }
        t.boundary_gate.data.extend_from_slice(&log.boundary_gate);
        t.boundary_gate.rows += 1;
        if !log.terminal.is_empty() {
            for (a, end) in log.terminal_endpoints.iter().enumerate() {
                let ok = xy_distance_m(*end, target) <= SUCCESS_M;
                let orig = xy_distance_m(log.x_t, target) <= SUCCESS_M;
                t.terminal_group.push(gi as i64);
                t.terminal_outcome.push(match (orig, ok) {
                    (false, true) => 0,
                    (true, false) => 1,
                    (false, false) => 2,
                    (true, true) => 3,
                });
                let _ = a;
            }
            t.terminal.data.extend_from_slice(&log.terminal);
            t.terminal.rows += log.terminal_endpoints.len();
        }
        // Selector tokens, padded to K.
        let tok = &log.selector_tokens;
        if n > 0 && tok.len() != n * token_len {
            return Err(TablesError::SelectorLength {
                id: id.clone(),
                values: tok.len(),
                anchors: n,
                token_len,
            });
        }
        t.selector_tokens.extend_from_slice(tok);
        t.selector_tokens
            .extend(std::iter::repeat_n(0.0, (k_max - n.min(k_max)) * token_len));
        for k in 0..k_max {
            t.selector_mask.push(i64::from(k < n));
        }
        t.selector_target.push(target_k);
    }
    Ok(t)
}

/// The confirmation verifier's table (issue 16): one row per object visible from x_T after
/// the terminal step ([`crate::stages::confirm`]), from runs kept with feature logging.
/// Labels (training only): the candidate is the episode's target.
#[derive(Debug, Clone, Default)]
pub struct ConfirmTable {
    pub episode_ids: Vec<String>,
    pub rows: Table,
    /// Per row: the episode's index into `episode_ids`, the object id, 1 when it is the target.
    pub group: Vec<i64>,
    pub object_id: Vec<i64>,
    pub label: Vec<i64>,
    /// Per episode: 1 when the target is among the candidates.
    pub target_visible: Vec<i64>,
}

/// Builds the [`ConfirmTable`] of finished runs joined with their ground truth.
pub fn build_confirm_table(
    runs: &[(EpisodeId, EpisodeRun)],
    truth: &BTreeMap<EpisodeId, &Episode>,
) -> Result<ConfirmTable, TablesError> {
    let mut t = ConfirmTable::default();
    t.rows.cols = crate::stages::CONFIRM.len();
    for (gi, (id, run)) in runs.iter().enumerate() {
        let ep = truth
            .get(id)
            .ok_or_else(|| TablesError::NoTruth(id.clone()))?;
        let log = run
            .features
            .as_ref()
            .ok_or_else(|| TablesError::NoFeatures(id.clone()))?;
        t.episode_ids.push(id.to_string());
        let c = &log.confirm;
        let mut visible = false;
        for &oid in &c.object_ids {
            let is_target = oid == ep.id.object_id;
            visible |= is_target;
            t.group.push(gi as i64);
            t.object_id.push(oid);
            t.label.push(i64::from(is_target));
        }
        t.target_visible.push(i64::from(visible));
        t.rows.data.extend_from_slice(&c.rows);
        t.rows.rows += c.object_ids.len();
    }
    Ok(t)
}

fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let shape_s = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_s}, }}");
    // Magic (6) + version (2) + header length (2) + header, padded to 64 with a final \n.
    let total = 10 + h.len() + 1;
    h.push_str(&" ".repeat((64 - total % 64) % 64));
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out
}

pub fn npy_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let mut out = npy_header("<f4", shape);
    for x in data {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

pub fn npy_i64(shape: &[usize], data: &[i64]) -> Vec<u8> {
    let mut out = npy_header("<i8", shape);
    for x in data {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

#[derive(Serialize)]
struct TableMeta<'a> {
    features: Vec<String>,
    schema_hash: String,
    shape: Vec<usize>,
    file: &'a str,
}

/// Writes the tables into `dir` (each file atomically), with `tables.json` (`meta` is merged
/// into it: seed, split, data hash, ...).
pub fn write_tables(
    dir: &Path,
    t: &Tables,
    selector_features: &[String],
    meta: serde_json::Value,
) -> Result<(), TablesError> {
    std::fs::create_dir_all(dir).map_err(|error| TablesError::CreateDir {
        dir: dir.display().to_string(),
        error,
    })?;
    let write = |name: &str, bytes: Vec<u8>| {
        lguvi_core::source::write_atomic(&dir.join(name), &bytes).map_err(|error| {
            TablesError::Write {
                file: dir.join(name).display().to_string(),
                error,
            }
        })
    };
    write_arrays(t, &write)?;
    let doc = tables_json(t, selector_features, meta);
    let mut bytes = serde_json::to_vec_pretty(&doc).map_err(TablesError::Json)?;
    bytes.push(b'\n');
    write("tables.json", bytes)
}

/// Every table's `.npy` file, through `write`.
fn write_arrays<W>(t: &Tables, write: &W) -> Result<(), TablesError>
where
    W: Fn(&str, Vec<u8>) -> Result<(), TablesError>,
{
    let ne = t.episode_ids.len();
    write(
        "pre_gate.npy",
        npy_f32(&[t.pre_gate.rows, t.pre_gate.cols], &t.pre_gate.data),
    )?;
    write(
        "pre_ranker.npy",
        npy_f32(&[t.pre_ranker.rows, t.pre_ranker.cols], &t.pre_ranker.data),
    )?;
    write(
        "boundary_gate.npy",
        npy_f32(
            &[t.boundary_gate.rows, t.boundary_gate.cols],
            &t.boundary_gate.data,
        ),
    )?;
    write(
        "terminal.npy",
        npy_f32(&[t.terminal.rows, t.terminal.cols], &t.terminal.data),
    )?;
    write(
        "selector_tokens.npy",
        npy_f32(&[ne, t.selector_k, t.selector_t], &t.selector_tokens),
    )?;
    write(
        "selector_mask.npy",
        npy_i64(&[ne, t.selector_k], &t.selector_mask),
    )?;
    write("selector_target.npy", npy_i64(&[ne], &t.selector_target))?;
    write("ne.npy", npy_f32(&[ne], &t.ne))?;
    write("s0.npy", npy_i64(&[ne], &t.s0))?;
    write("c0.npy", npy_i64(&[ne], &t.c0))?;
    write("teacher_class.npy", npy_i64(&[ne], &t.teacher_class))?;
    write("y_boundary.npy", npy_i64(&[ne], &t.y_boundary))?;
    write(
        "ranker_group.npy",
        npy_i64(&[t.ranker_group.len()], &t.ranker_group),
    )?;
    write(
        "ranker_class.npy",
        npy_i64(&[t.ranker_class.len()], &t.ranker_class),
    )?;
    write(
        "terminal_group.npy",
        npy_i64(&[t.terminal_group.len()], &t.terminal_group),
    )?;
    write(
        "terminal_outcome.npy",
        npy_i64(&[t.terminal_outcome.len()], &t.terminal_outcome),
    )?;
    Ok(())
}

/// `tables.json`: the format, the episodes, each table's features, schema hash, shape and
/// file, with `meta` merged in.
fn tables_json(
    t: &Tables,
    selector_features: &[String],
    meta: serde_json::Value,
) -> serde_json::Value {
    let ne = t.episode_ids.len();
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let hash = |v: &[String]| {
        let r: Vec<&str> = v.iter().map(String::as_str).collect();
        crate::bundle::schema_hash(&r)
    };
    let mut tables = BTreeMap::new();
    for (name, feats, rows, file) in [
        ("pre_gate", names(PRE_GATE), t.pre_gate.rows, "pre_gate.npy"),
        (
            "pre_ranker",
            names(PRE_RANKER),
            t.pre_ranker.rows,
            "pre_ranker.npy",
        ),
        (
            "boundary_gate",
            names(BOUNDARY_GATE),
            t.boundary_gate.rows,
            "boundary_gate.npy",
        ),
        ("terminal", names(TERMINAL), t.terminal.rows, "terminal.npy"),
    ] {
        let h = hash(&feats);
        let cols = feats.len();
        tables.insert(
            name,
            TableMeta {
                features: feats,
                schema_hash: h,
                shape: vec![rows, cols],
                file,
            },
        );
    }
    tables.insert(
        "selector",
        TableMeta {
            features: selector_features.to_vec(),
            schema_hash: hash(selector_features),
            shape: vec![ne, t.selector_k, t.selector_t],
            file: "selector_tokens.npy",
        },
    );
    let mut doc = serde_json::json!({
        "format": "raco-tables/1",
        "episodes": ne,
        "episode_ids": t.episode_ids,
        "tables": tables,
    });
    if let (Some(d), serde_json::Value::Object(m)) = (doc.as_object_mut(), meta) {
        for (k, v) in m {
            d.insert(k, v);
        }
    }
    doc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned() {
        let b = npy_f32(&[2, 3], &[0.0; 6]);
        assert_eq!(&b[..6], b"\x93NUMPY");
        let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hl) % 64, 0);
        assert_eq!(b.len(), 10 + hl + 24);
    }
}
