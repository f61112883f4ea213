//! The trajectories to score, as every reader builds them: [`TrajectorySet`] of
//! [`MethodTrajectory`], and [`TrajectoryError`]. Shared by the format dispatch in
//! `trajectories` and the MCAP reader in `recording` (which `trajectories` calls), so neither
//! imports the other; the public path is `lguvi_core::trajectories::*`, re-exported from here.

use std::collections::BTreeMap;

use crate::model::{EpisodeId, one_line};

/// A method's flight for one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodTrajectory {
    /// At least one point; the last is the terminal state x_T.
    pub points: Vec<[f64; 3]>,
    /// The method's explicit object choice, when it makes one.
    pub predicted_object_id: Option<i64>,
    pub stage_boundaries: Vec<usize>,
    /// Index of the point where each action step ended, non-decreasing and `< points.len()`;
    /// empty when the trajectory is logged once per action step already (or has no steps).
    pub action_ends: Vec<usize>,
    /// The UAV's yaw at x_T (radians, counter-clockwise from +x) when the file gives one: the
    /// 4th number of the last point (native JSONL, CityNav result JSON), the teacher's last
    /// recorded pose. `None`: the camera of the Visible diagnostic takes the heading of the last
    /// non-zero move (see [`MethodTrajectory::stop_yaw`]).
    pub stop_yaw_rad: Option<f64>,
    /// The UAV's altitude (z) at x_T when x_T is not itself a pose of the UAV: the teacher's
    /// terminal point is the annotator's marker (on the target), its camera stays at the last
    /// recorded pose's z. `None`: x_T's own z.
    pub stop_camera_z: Option<f64>,
}

impl MethodTrajectory {
    /// A trajectory logged as it is scored (no finer poses to sample).
    pub fn new(points: Vec<[f64; 3]>, predicted_object_id: Option<i64>) -> MethodTrajectory {
        MethodTrajectory {
            points,
            predicted_object_id,
            stage_boundaries: Vec::new(),
            action_ends: Vec::new(),
            stop_yaw_rad: None,
            stop_camera_z: None,
        }
    }

    /// The yaw of the camera at x_T: [`MethodTrajectory::stop_yaw_rad`] when given (and finite);
    /// else the heading (atan2 of the xy step) of the last move between logged points that
    /// changes x or y; else 0.
    pub fn stop_yaw(&self) -> f64 {
        if let Some(y) = self.stop_yaw_rad.filter(|y| y.is_finite()) {
            return y;
        }
        self.points
            .windows(2)
            .rev()
            .find_map(|w| {
                let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
                (dx != 0.0 || dy != 0.0).then(|| dy.atan2(dx))
            })
            .unwrap_or(0.0)
    }

    /// The points an evaluator that logs one pose per action step sees: the first point, the
    /// point at the end of each action step (repeats dropped), and the last point. Without
    /// `action_ends` (or with `per_action_step` false) every point as logged.
    pub fn scored_points(&self, per_action_step: bool) -> std::borrow::Cow<'_, [[f64; 3]]> {
        if !per_action_step || self.action_ends.is_empty() {
            return std::borrow::Cow::Borrowed(&self.points);
        }
        let last = self.points.len() - 1;
        let mut idx: Vec<usize> = Vec::with_capacity(self.action_ends.len() + 2);
        idx.push(0);
        for &e in self.action_ends.iter().chain(std::iter::once(&last)) {
            let e = e.min(last);
            if idx.last() != Some(&e) {
                idx.push(e);
            }
        }
        std::borrow::Cow::Owned(idx.into_iter().map(|i| self.points[i]).collect())
    }
}

/// Checks `action_ends` against a trajectory of `n` points: (field, reason) on error.
pub fn check_action_ends(ends: &[usize], n: usize) -> Result<(), (String, String)> {
    for (i, &e) in ends.iter().enumerate() {
        if e >= n {
            return Err((
                format!("action_ends[{i}]"),
                format!("index {e} is past the last of the {n} points"),
            ));
        }
        if i > 0 && e < ends[i - 1] {
            return Err((
                format!("action_ends[{i}]"),
                format!("index {e} is before the previous one ({})", ends[i - 1]),
            ));
        }
    }
    Ok(())
}

/// Trajectories keyed by episode.
#[derive(Debug, Clone, Default)]
pub struct TrajectorySet {
    pub by_episode: BTreeMap<EpisodeId, MethodTrajectory>,
    /// `native_jsonl`, `citynav_result_json` or `teacher`.
    pub format: &'static str,
    pub source: String,
}

#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The reason is in the message, not a `source`: `{:#}` chains would print it twice.
    #[error("cannot read trajectories: {error}: {path}")]
    Io { path: String, error: std::io::Error },
    #[error("{}, field `{}`: {}: {path}", one_line(.what), one_line(.field), one_line(.reason))]
    Record {
        path: String,
        /// "line 12" or "record `('m', 1, 0)`"
        what: String,
        field: String,
        reason: String,
    },
    #[error("{}: duplicate trajectory for episode {}: {path}", one_line(.what), one_line(.episode))]
    Duplicate {
        path: String,
        what: String,
        episode: String,
    },
    #[error(
        "not a trajectory file (expected JSONL lines or a CityNav result JSON with `trajectory_logs`): {}: {path}",
        one_line(.reason)
    )]
    Format { path: String, reason: String },
    /// `reason` may quote the file's own strings (topics, episode ids): kept on one line.
    #[error("bad MCAP recording: {}: {path}", one_line(.reason))]
    Mcap { path: String, reason: String },
}
