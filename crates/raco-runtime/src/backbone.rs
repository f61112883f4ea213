//! The backbone interface: any two-stage UAV-VLN model RACO wraps.
//!
//! A backbone predicts the coarse goal g0 (with optional scores for the objects it considered),
//! lets the executor fly Stage 1, and drives Stage 2 from the handoff state one action at a
//! time. It may also offer a text feature of the instruction in the same space as the map's
//! image features (a CLIP-like encoder), which RACO's candidate selector uses.
//!
//! The trait is object-safe (`&dyn Backbone`), so Python objects can stand behind it.
//!
//! Built-in backbones: [`crate::world::SimulatedBackbone`] (the embedded dataset's simulated
//! HETT-like model, which may read the world like a perception model would) and
//! [`ReplayBackbone`] (recorded outputs). [`Recorder`] wraps any backbone and records what it
//! said, in the replay format.
//!
//! # Replay format (JSONL, one episode per line)
//! `{"key": "<episode key>", "coarse_goal": [x, y, z], "object_scores": [[id, s], ...],
//!   "text_feature": [f32...] | null, "handoff": [x, y] | null, "stage2": [[x, y] | null, ...]}`
//! `stage2` lists the Stage-2 actions as move targets (`null` = stop) given from `handoff`.
//!
//! When RACO moves the goal, the recorded Stage 2 started from a different handoff than the one
//! RACO produces. The replay backbone then *translates* the recorded Stage-2 targets by the
//! difference between the new and the recorded handoff (the local policy is replayed relative
//! to where it starts). This is an approximation: a real backbone would see other images from
//! the new handoff. With an unchanged handoff the replay is exact.

use std::collections::BTreeMap;
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::executor::Flight;
use crate::view::{RuntimeEpisode, SceneView};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("backbone {backbone}: {message}")]
pub struct BackboneError {
    pub backbone: String,
    pub message: String,
}

/// Why replay records were refused; each message is one line naming the file and the line
/// (record), and the field where there is one. (No `source()`: the message already holds the
/// cause, so a chain printed with `{:#}` does not repeat it.)
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read backbone records: {error}: {file}")]
    Read { file: String, error: std::io::Error },
    #[error("line {line}: bad backbone record: invalid UTF-8 at byte {byte}: {file}")]
    Utf8 {
        line: usize,
        byte: usize,
        file: String,
    },
    /// `field` and `message` are already on one line.
    #[error("line {line}, field `{field}`: bad backbone record: {message}: {file}")]
    Record {
        line: usize,
        field: String,
        message: String,
        file: String,
    },
    /// The first line names the recorded backbone and does not parse as that header.
    #[error("line {line}, field `{field}`: bad replay header: {message}: {file}")]
    Header {
        line: usize,
        field: String,
        message: String,
        file: String,
    },
}

/// What the backbone says before Stage 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoarseOutput {
    pub coarse_goal: [f64; 3],
    /// Scores of objects the backbone considered (object id, score); may be empty.
    #[serde(default)]
    pub object_scores: Vec<(i64, f32)>,
}

/// What Stage 2 sees when asked for its next action.
#[derive(Debug)]
pub struct Stage2Context<'a> {
    pub flight: &'a Flight,
    /// Where Stage 2 began (the handoff, after any boundary replan).
    pub handoff: [f64; 2],
    /// The UAV's heading there (radians, counter-clockwise from +x), the same at every step.
    pub handoff_yaw: f64,
    /// The coarse goal in force: Stage 1's, or p(a_B*) after a boundary replan (S1.3).
    pub coarse_goal: [f64; 3],
    /// How many Stage-2 actions were taken so far.
    pub step: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Stage2Action {
    /// One coarse step toward this point.
    MoveTo([f64; 2]),
    Stop,
}

/// Who a backbone is: what a bundle records as the backbone it was trained for, and what a run
/// is checked against (`session::Session::open`). Two identities are the same backbone when
/// their names agree and, where both carry one, their `sha256` too; the kind is not compared, so
/// a replay of the simulated backbone's outputs is that backbone.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BackboneIdentity {
    /// `simulated`, `python`, `replay` (a recording that does not say whose it is), `external`.
    pub kind: String,
    /// The backbone's name, e.g. `simulated-hett`, a Python backbone's `name`.
    pub name: String,
    /// sha256 of what fixes its behaviour: the simulator's parameters, a Python backbone's
    /// `fingerprint`, an anonymous recording's bytes. `None` where nothing is known.
    #[serde(default)]
    pub sha256: Option<String>,
}

impl BackboneIdentity {
    /// An identity whose `sha256` is that of `fingerprint` (parameters, weights, a version).
    pub fn fingerprinted(kind: &str, name: &str, fingerprint: &[u8]) -> Self {
        BackboneIdentity {
            kind: kind.to_string(),
            name: name.to_string(),
            sha256: Some(lguvi_core::hash::sha256_hex(fingerprint)),
        }
    }

    /// Whether `self` and `other` are the same backbone (see the type's docs).
    pub fn same_backbone(&self, other: &BackboneIdentity) -> bool {
        self.name == other.name
            && match (&self.sha256, &other.sha256) {
                (Some(a), Some(b)) => a == b,
                _ => true,
            }
    }

    /// `name (sha256 12 hex)` for messages.
    pub fn describe(&self) -> String {
        match &self.sha256 {
            Some(h) => format!(
                "{} ({}, sha256 {})",
                self.name,
                self.kind,
                &h[..h.len().min(12)]
            ),
            None => format!("{} ({}, no fingerprint)", self.name, self.kind),
        }
    }
}

pub trait Backbone: Send + Sync {
    fn name(&self) -> &str;
    /// The identity a bundle is bound to; by default the name alone.
    fn identity(&self) -> BackboneIdentity {
        BackboneIdentity {
            kind: "external".to_string(),
            name: self.name().to_string(),
            sha256: None,
        }
    }
    fn coarse_goal(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
    ) -> Result<CoarseOutput, BackboneError>;
    fn stage2_action(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
        ctx: &Stage2Context<'_>,
    ) -> Result<Stage2Action, BackboneError>;
    /// A text feature of the instruction in the image-feature space, if the backbone has one.
    fn text_feature(&self, _ep: &RuntimeEpisode) -> Option<Vec<f32>> {
        None
    }
    /// Whether the runner should call [`Backbone::coarse_goal_batch`] once for a chunk's
    /// episodes and fly their Stage 2 in lock step through [`Backbone::stage2_action_batch`]
    /// (a model that runs faster on batches). By default each episode is flown alone, in order.
    fn batches(&self) -> bool {
        false
    }
    /// [`Backbone::coarse_goal`] of several episodes, in their order. A batching backbone must
    /// give each episode what a call of its own would (the runs may not depend on the chunk).
    fn coarse_goal_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView)],
    ) -> Vec<Result<CoarseOutput, BackboneError>> {
        items
            .iter()
            .map(|(ep, scene)| self.coarse_goal(ep, scene))
            .collect()
    }
    /// [`Backbone::stage2_action`] of several episodes at their current step, in their order.
    fn stage2_action_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView, Stage2Context<'_>)],
    ) -> Vec<Result<Stage2Action, BackboneError>> {
        items
            .iter()
            .map(|(ep, scene, ctx)| self.stage2_action(ep, scene, ctx))
            .collect()
    }
}

/// One episode's recorded backbone outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BackboneRecord {
    pub key: String,
    pub coarse_goal: [f64; 3],
    #[serde(default)]
    pub object_scores: Vec<(i64, f32)>,
    #[serde(default)]
    pub text_feature: Option<Vec<f32>>,
    /// None when Stage 2 never ran (budget spent).
    #[serde(default)]
    pub handoff: Option<[f64; 2]>,
    #[serde(default)]
    pub stage2: Vec<Option<[f64; 2]>>,
}

/// Records every output of the wrapped backbone.
pub struct Recorder<'b> {
    inner: &'b dyn Backbone,
    records: Mutex<BTreeMap<String, BackboneRecord>>,
}

impl<'b> Recorder<'b> {
    pub fn new(inner: &'b dyn Backbone) -> Self {
        Recorder {
            inner,
            records: Mutex::new(BTreeMap::new()),
        }
    }

    /// The records, sorted by key.
    pub fn into_records(self) -> Vec<BackboneRecord> {
        self.records
            .into_inner()
            .unwrap_or_else(|e| e.into_inner())
            .into_values()
            .collect()
    }

    fn with<R>(&self, f: impl FnOnce(&mut BTreeMap<String, BackboneRecord>) -> R) -> R {
        let mut g = self.records.lock().unwrap_or_else(|e| e.into_inner());
        f(&mut g)
    }

    /// Records an episode's coarse goal (a new record: Stage 2 starts empty).
    fn record_coarse(&self, ep: &RuntimeEpisode, out: &CoarseOutput) {
        let text = self.inner.text_feature(ep);
        self.with(|m| {
            m.insert(
                ep.key().to_string(),
                BackboneRecord {
                    key: ep.key().to_string(),
                    coarse_goal: out.coarse_goal,
                    object_scores: out.object_scores.clone(),
                    text_feature: text,
                    handoff: None,
                    stage2: Vec::new(),
                },
            )
        });
    }

    /// Records one Stage-2 action (the handoff with the first).
    fn record_stage2(&self, ep: &RuntimeEpisode, ctx: &Stage2Context<'_>, a: Stage2Action) {
        self.with(|m| {
            if let Some(r) = m.get_mut(ep.key()) {
                if ctx.step == 0 {
                    r.handoff = Some(ctx.handoff);
                    r.stage2.clear();
                }
                r.stage2.push(match a {
                    Stage2Action::MoveTo(p) => Some(p),
                    Stage2Action::Stop => None,
                });
            }
        });
    }
}

/// Passes every call on, batches included (a batching backbone stays batched while it is
/// recorded), and records what came back.
impl Backbone for Recorder<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn identity(&self) -> BackboneIdentity {
        self.inner.identity()
    }

    fn coarse_goal(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
    ) -> Result<CoarseOutput, BackboneError> {
        let out = self.inner.coarse_goal(ep, scene)?;
        self.record_coarse(ep, &out);
        Ok(out)
    }

    fn stage2_action(
        &self,
        ep: &RuntimeEpisode,
        scene: &SceneView,
        ctx: &Stage2Context<'_>,
    ) -> Result<Stage2Action, BackboneError> {
        let a = self.inner.stage2_action(ep, scene, ctx)?;
        self.record_stage2(ep, ctx, a);
        Ok(a)
    }

    fn batches(&self) -> bool {
        self.inner.batches()
    }

    fn coarse_goal_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView)],
    ) -> Vec<Result<CoarseOutput, BackboneError>> {
        let outs = self.inner.coarse_goal_batch(items);
        for ((ep, _), out) in items.iter().zip(&outs) {
            if let Ok(out) = out {
                self.record_coarse(ep, out);
            }
        }
        outs
    }

    fn stage2_action_batch(
        &self,
        items: &[(&RuntimeEpisode, &SceneView, Stage2Context<'_>)],
    ) -> Vec<Result<Stage2Action, BackboneError>> {
        let outs = self.inner.stage2_action_batch(items);
        for ((ep, _, ctx), a) in items.iter().zip(&outs) {
            if let Ok(a) = a {
                self.record_stage2(ep, ctx, *a);
            }
        }
        outs
    }

    fn text_feature(&self, ep: &RuntimeEpisode) -> Option<Vec<f32>> {
        self.inner.text_feature(ep)
    }
}

/// Replays recorded outputs (see the module doc for what happens when RACO moves the goal).
#[derive(Debug, Clone, Default)]
pub struct ReplayBackbone {
    records: BTreeMap<String, BackboneRecord>,
    /// `replay (FILE)` when read from a file, so that errors name it.
    label: String,
    /// Whose outputs these are: the file's `recorded_backbone` header, else an anonymous
    /// recording identified by the sha256 of its bytes.
    recorded: Option<BackboneIdentity>,
}

/// The optional first line of a replay file: the identity of the backbone it recorded.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReplayHeader {
    recorded_backbone: BackboneIdentity,
}

impl ReplayBackbone {
    pub fn new(records: impl IntoIterator<Item = BackboneRecord>) -> Self {
        ReplayBackbone {
            records: records.into_iter().map(|r| (r.key.clone(), r)).collect(),
            label: "replay".to_string(),
            recorded: None,
        }
    }

    /// Reads the JSONL replay format; errors name the file, line (record) and field. Non-finite
    /// numbers and a second record for the same episode key are refused: either would replay
    /// silently wrong flights.
    pub fn from_jsonl(path: &std::path::Path) -> Result<Self, ReplayError> {
        let bytes = lguvi_core::source::read_input(path, lguvi_core::source::InputKind::Replay)
            .map_err(|error| ReplayError::Read {
                file: path.display().to_string(),
                error,
            })?;
        let text = std::str::from_utf8(&bytes).map_err(|e| {
            let line = bytes[..e.valid_up_to()]
                .iter()
                .filter(|b| **b == b'\n')
                .count()
                + 1;
            ReplayError::Utf8 {
                line,
                byte: e.valid_up_to(),
                file: path.display().to_string(),
            }
        })?;
        Self::from_jsonl_text(text, &path.display().to_string())
    }

    /// [`ReplayBackbone::from_jsonl`] after reading the file; `file` names it in messages.
    pub fn from_jsonl_text(text: &str, file: &str) -> Result<Self, ReplayError> {
        let mut out: Vec<BackboneRecord> = Vec::new();
        let mut first: BTreeMap<String, usize> = BTreeMap::new();
        let mut recorded = None;
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            // The first record may be the header naming the recorded backbone.
            if out.is_empty() && recorded.is_none() && line.contains("\"recorded_backbone\"") {
                let h: ReplayHeader =
                    crate::view::from_json_at(line.as_bytes()).map_err(|(field, msg)| {
                        ReplayError::Header {
                            line: i + 1,
                            field: lguvi_core::model::one_line(&field).to_string(),
                            message: lguvi_core::model::one_line(&msg).to_string(),
                            file: file.to_string(),
                        }
                    })?;
                recorded = Some(h.recorded_backbone);
                continue;
            }
            // serde quotes unknown keys raw: keep the message on one line.
            let bad = |field: &str, msg: &str| ReplayError::Record {
                line: i + 1,
                field: lguvi_core::model::one_line(field).to_string(),
                message: lguvi_core::model::one_line(msg).to_string(),
                file: file.to_string(),
            };
            let r: BackboneRecord = crate::view::from_json_at(line.as_bytes())
                .map_err(|(field, msg)| bad(&field, &msg))?;
            let finite = |field: &str, xs: &[f64]| match xs.iter().position(|x| !x.is_finite()) {
                Some(k) => Err(bad(&format!("{field}[{k}]"), "not a finite number")),
                None => Ok(()),
            };
            finite("coarse_goal", &r.coarse_goal)?;
            // Positions (the coarse goal, the handoff point, Stage-2 waypoints) within the
            // coordinate range every reader accepts.
            let in_range = |field: &str, xs: &[f64]| match xs
                .iter()
                .enumerate()
                .find_map(|(k, x)| lguvi_core::model::coord_out_of_range(*x).map(|w| (k, w)))
            {
                Some((k, why)) => Err(bad(&format!("{field}[{k}]"), &why)),
                None => Ok(()),
            };
            in_range("coarse_goal", &r.coarse_goal)?;
            if let Some(t) = &r.text_feature {
                let t: Vec<f64> = t.iter().map(|x| f64::from(*x)).collect();
                finite("text_feature", &t)?;
            }
            if let Some(h) = &r.handoff {
                finite("handoff", h)?;
                in_range("handoff", h)?;
            }
            for (s, step) in r.stage2.iter().enumerate() {
                if let Some(xy) = step {
                    finite(&format!("stage2[{s}]"), xy)?;
                    in_range(&format!("stage2[{s}]"), xy)?;
                }
            }
            if let Some(k) = r.object_scores.iter().position(|(_, s)| !s.is_finite()) {
                return Err(bad(
                    &format!("object_scores[{k}][1]"),
                    "not a finite number",
                ));
            }
            if let Some(prev) = first.insert(r.key.clone(), i + 1) {
                return Err(bad(
                    "key",
                    &format!("duplicate episode key {}, first at line {prev}", r.key),
                ));
            }
            out.push(r);
        }
        let mut replay = Self::new(out);
        replay.label = format!("replay ({file})");
        // Without a header the recording is anonymous, identified by its own bytes.
        replay.recorded = Some(recorded.unwrap_or_else(|| BackboneIdentity {
            kind: "replay".to_string(),
            name: "anonymous recording".to_string(),
            sha256: Some(lguvi_core::hash::sha256_hex(text.as_bytes())),
        }));
        Ok(replay)
    }

    /// The records by episode key.
    pub fn records(&self) -> &BTreeMap<String, BackboneRecord> {
        &self.records
    }

    /// The replay format, after a `recorded_backbone` header line naming whose outputs these
    /// are (when known), so a bundle trained on them is bound to that backbone.
    pub fn to_jsonl(
        recorded: Option<&BackboneIdentity>,
        records: &[BackboneRecord],
    ) -> Result<Vec<u8>, serde_json::Error> {
        let mut out = Vec::new();
        if let Some(id) = recorded {
            serde_json::to_writer(
                &mut out,
                &ReplayHeader {
                    recorded_backbone: id.clone(),
                },
            )?;
            out.push(b'\n');
        }
        for r in records {
            serde_json::to_writer(&mut out, r)?;
            out.push(b'\n');
        }
        Ok(out)
    }

    fn get(&self, ep: &RuntimeEpisode) -> Result<&BackboneRecord, BackboneError> {
        self.records.get(ep.key()).ok_or_else(|| BackboneError {
            backbone: self.name().to_string(),
            message: format!("no record for episode key {}", ep.key()),
        })
    }
}

impl Backbone for ReplayBackbone {
    /// The recorded backbone's identity (its header), else the recording's own (by its
    /// bytes); records built in memory (`ReplayBackbone::new`) have only their name.
    fn identity(&self) -> BackboneIdentity {
        self.recorded.clone().unwrap_or_else(|| BackboneIdentity {
            kind: "replay".to_string(),
            name: "records in memory".to_string(),
            sha256: None,
        })
    }

    fn name(&self) -> &str {
        if self.label.is_empty() {
            "replay"
        } else {
            &self.label
        }
    }

    fn coarse_goal(
        &self,
        ep: &RuntimeEpisode,
        _scene: &SceneView,
    ) -> Result<CoarseOutput, BackboneError> {
        let r = self.get(ep)?;
        Ok(CoarseOutput {
            coarse_goal: r.coarse_goal,
            object_scores: r.object_scores.clone(),
        })
    }

    fn stage2_action(
        &self,
        ep: &RuntimeEpisode,
        _scene: &SceneView,
        ctx: &Stage2Context<'_>,
    ) -> Result<Stage2Action, BackboneError> {
        let r = self.get(ep)?;
        let (ox, oy) = match r.handoff {
            Some(h) => (ctx.handoff[0] - h[0], ctx.handoff[1] - h[1]),
            None => (0.0, 0.0),
        };
        Ok(match r.stage2.get(ctx.step) {
            Some(Some(p)) => Stage2Action::MoveTo([p[0] + ox, p[1] + oy]),
            _ => Stage2Action::Stop,
        })
    }

    fn text_feature(&self, ep: &RuntimeEpisode) -> Option<Vec<f32>> {
        self.records
            .get(ep.key())
            .and_then(|r| r.text_feature.clone())
    }
}
