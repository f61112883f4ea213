//! The simulated backbone's parameters: one versioned data file, every value with its source.
//!
//! The default is `crates/raco-runtime/data/sim_hett_camera.toml` (Stage 2 sees through the
//! shared camera model), compiled in; `sim_hett.toml` beside it is the same simulator with the
//! yaw-free disc of this project's first runs (the default until 2026-12-24). `--sim-params FILE`
//! (the CLI) or [`SimParams::from_file`] reads another file of the same format. Every result
//! names the file through the backbone identity ([`SimParamFile::sha256`]: the sha256 of the
//! file's bytes), so two results came from the same simulator exactly when that hash agrees.
//!
//! A parameter is a table `{ value, source }` with an optional `fit` saying how
//! `raco-cli calibrate-sim` set it (the values marked `fit` are the only ones that command
//! writes; it reads Train Seen and the published figures of `../shared/notes/PUBLISHED-FIGURES.md`
//! and nothing else). Pairs are `[seen maps, unseen maps]`.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// The compiled-in parameter file.
pub const DEFAULT_FILE_TEXT: &str = include_str!("../../data/sim_hett_camera.toml");
/// How results name the compiled-in file.
pub const DEFAULT_FILE_NAME: &str = "crates/raco-runtime/data/sim_hett_camera.toml";
/// The format this runtime reads.
pub const FORMAT: &str = "sim-hett/2";

/// One parameter: its value and where the value comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sourced<T> {
    pub value: T,
    /// A published statistic, a CityNav/HETT fact, or `free — ...` (see docs/raco.md).
    pub source: String,
    /// How `raco-cli calibrate-sim` sets it (absent: the command leaves it alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<String>,
}

/// What `raco-cli calibrate-sim` read and reached (written by it; informational).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    pub command: String,
    pub data: String,
    pub episodes: usize,
    pub seed: u64,
    /// `statistic = [target, reached]`.
    pub targets: std::collections::BTreeMap<String, [f64; 2]>,
}

/// What Stage 2 perceives from the handoff.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage2View {
    /// Every object whose centre lies within `camera_radius_m` of the handoff (2-D), whatever
    /// the yaw, and nothing occludes. What a file without `[stage2_view]` (such as
    /// `sim_hett.toml`) flies.
    #[default]
    Disc,
    /// What the camera sees at the handoff pose: the footprint of the UAV's pose and yaw, with
    /// occlusion by the buildings' volumes, through the perception model every looking backbone
    /// shares ([`crate::view::perception_scene`], [`lguvi_core::perception`]).
    Camera,
}

/// The file, as read and written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimParamFile {
    pub format: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
    pub params: SourcedParams,
    /// Stage 2's perception (absent: [`Stage2View::Disc`]). A table of its own, not one of
    /// `params`, so that a file without it keeps its bytes, and its sha256, as it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stage2_view: Option<Sourced<Stage2View>>,
}

macro_rules! sim_params {
    ($($(#[doc = $doc:literal])* $name:ident : $t:ty,)*) => {
        /// The parameters as the simulator uses them.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize)]
        pub struct SimParams {
            $($(#[doc = $doc])* pub $name: $t,)*
        }

        /// Every parameter with its source, as the file holds them.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct SourcedParams {
            $(pub $name: Sourced<$t>,)*
        }

        impl SourcedParams {
            pub fn values(&self) -> SimParams {
                SimParams { $($name: self.$name.value,)* }
            }

            /// `(name, source, fit)` of every parameter, in file order.
            pub fn sources(&self) -> Vec<(&'static str, &str, Option<&str>)> {
                vec![$((stringify!($name), self.$name.source.as_str(), self.$name.fit.as_deref()),)*]
            }

            /// Replaces the values, keeping every source.
            pub fn set_values(&mut self, p: &SimParams) {
                $(self.$name.value = p.$name;)*
            }
        }
    };
}

sim_params! {
    /// Probability that g0 lands near a wrong object (the far-off mode).
    p_far: [f64; 2],
    /// Distance band of the wrong object of the far-off mode from the target, m.
    far_band_m: [f64; 2],
    /// Drift to a look-alike: p = min(max, (base + per_lookalike n)(1 + unseen_factor u)).
    drift_base: f64,
    drift_per_lookalike: f64,
    drift_unseen_factor: f64,
    drift_max: f64,
    /// A look-alike: same type, every described attribute shared, within this radius, m.
    lookalike_radius_m: f64,
    /// Nearer look-alikes are likelier: weight 1 / (1 + d / scale).
    drift_distance_scale_m: f64,
    /// One g0 noise model for every mode: the chosen object's centre + N(0, σ²) per axis, m.
    goal_sigma_m: [f64; 2],
    /// Stage 1 scores the objects within this radius of g0, m.
    score_radius_m: f64,
    /// Noise of Stage 1's object scores (σ).
    score_noise: f64,
    /// The camera footprint's radius at the flight altitude, m.
    camera_radius_m: f64,
    /// Observation noise of an image feature (σ of a unit vector's norm).
    obs_noise: [f64; 2],
    /// Stage 2 prefers nearer objects: score − penalty · d / camera radius.
    distance_penalty: f64,
    /// Noise of Stage 2's choice score (σ).
    choice_noise: f64,
    /// Probability of a close stop: within |N(0, close_sigma²)| (capped) of the object's centre.
    p_close_stop: [f64; 2],
    close_sigma_m: f64,
    close_cap_m: f64,
    /// Otherwise a near-miss with this probability, this far from the object's geometry.
    p_near_miss: [f64; 2],
    near_miss_m: [f64; 2],
    /// Otherwise it wanders off: this far from the object's geometry, m.
    wander_m: [f64; 2],
    /// Measure near-miss and wander-off stops from the footprint of a region type (true) or
    /// from every object's centre (false).
    stops_from_footprint: bool,
    /// The stop lies on the side Stage 2 came from, ± N(0, σ²), degrees.
    approach_sigma_deg: f64,
    /// The text encoder's attention decays with word position: weight exp(−i / decay).
    word_decay: f64,
}

/// Why a parameter file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SimParamsError {
    #[error("cannot read the simulator parameter file {file}: {error}")]
    Read {
        file: String,
        #[source]
        error: std::io::Error,
    },
    #[error("simulator parameter file {file}: {reason}")]
    Parse { file: String, reason: String },
    #[error(
        "simulator parameter file {file}: format `{found}` is not the one this runtime reads ({FORMAT})"
    )]
    Format { file: String, found: String },
    #[error("simulator parameter file {file}: parameter `{name}`: {reason}")]
    Invalid {
        file: String,
        name: &'static str,
        reason: String,
    },
}

impl SimParamFile {
    /// Parses and checks a parameter file's text (`file` names it in errors).
    pub fn parse(text: &str, file: &str) -> Result<SimParamFile, SimParamsError> {
        let parsed: SimParamFile = toml::from_str(text).map_err(|e| SimParamsError::Parse {
            file: file.to_string(),
            reason: e.to_string().trim_end().replace('\n', " "),
        })?;
        if parsed.format != FORMAT {
            return Err(SimParamsError::Format {
                file: file.to_string(),
                found: parsed.format,
            });
        }
        for (name, source, _) in parsed.params.sources() {
            if source.trim().is_empty() {
                return Err(SimParamsError::Invalid {
                    file: file.to_string(),
                    name,
                    reason: "has no source (every parameter says where its value comes from)"
                        .into(),
                });
            }
        }
        if let Some(v) = &parsed.stage2_view
            && v.source.trim().is_empty()
        {
            return Err(SimParamsError::Invalid {
                file: file.to_string(),
                name: "stage2_view",
                reason: "has no source (every parameter says where its value comes from)".into(),
            });
        }
        parsed.params.values().check(file)?;
        Ok(parsed)
    }

    /// Stage 2's perception: the file's `[stage2_view]`, else [`Stage2View::Disc`].
    pub fn view(&self) -> Stage2View {
        self.stage2_view
            .as_ref()
            .map_or(Stage2View::Disc, |v| v.value)
    }

    /// The compiled-in default.
    pub fn default_file() -> &'static SimParamFile {
        static FILE: std::sync::OnceLock<SimParamFile> = std::sync::OnceLock::new();
        FILE.get_or_init(|| {
            // The file is compiled in and checked by this module's tests and
            // `tests/simulator.rs`; a parse failure here is a build defect, not an input error.
            #[allow(clippy::expect_used)]
            Self::parse(DEFAULT_FILE_TEXT, DEFAULT_FILE_NAME)
                .expect("the compiled-in sim_hett_camera.toml parses")
        })
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The sha256 of the compiled-in file (the default simulator's identity), computed once.
    pub fn default_sha256() -> &'static str {
        static SHA: std::sync::OnceLock<String> = std::sync::OnceLock::new();
        SHA.get_or_init(|| Self::sha256(DEFAULT_FILE_TEXT))
    }

    /// The sha256 of a parameter file's bytes (what results record).
    pub fn sha256(text: &str) -> String {
        lguvi_core::hash::sha256_hex(text.as_bytes())
    }
}

impl SimParams {
    /// Reads a parameter file: its values, Stage 2's perception and the sha256 of its bytes.
    pub fn from_file(path: &Path) -> Result<(SimParams, Stage2View, String), SimParamsError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| SimParamsError::Read {
            file: file.clone(),
            error,
        })?;
        let parsed = SimParamFile::parse(&text, &file)?;
        Ok((
            parsed.params.values(),
            parsed.view(),
            SimParamFile::sha256(&text),
        ))
    }

    /// Probabilities in [0, 1], distances and scales finite and ≥ 0, bands ordered.
    pub fn check(&self, file: &str) -> Result<(), SimParamsError> {
        let bad = |name: &'static str, reason: String| SimParamsError::Invalid {
            file: file.to_string(),
            name,
            reason,
        };
        let probs: [(&'static str, &[f64]); 6] = [
            ("p_far", &self.p_far),
            ("p_close_stop", &self.p_close_stop),
            ("p_near_miss", &self.p_near_miss),
            ("drift_base", std::slice::from_ref(&self.drift_base)),
            (
                "drift_per_lookalike",
                std::slice::from_ref(&self.drift_per_lookalike),
            ),
            ("drift_max", std::slice::from_ref(&self.drift_max)),
        ];
        for (name, v) in probs {
            if let Some(x) = v.iter().find(|x| !(0.0..=1.0).contains(*x)) {
                return Err(bad(name, format!("{x} is not a probability in [0, 1]")));
            }
        }
        let scales: [(&'static str, &[f64]); 14] = [
            ("far_band_m", &self.far_band_m),
            ("goal_sigma_m", &self.goal_sigma_m),
            ("obs_noise", &self.obs_noise),
            ("near_miss_m", &self.near_miss_m),
            ("wander_m", &self.wander_m),
            (
                "drift_unseen_factor",
                std::slice::from_ref(&self.drift_unseen_factor),
            ),
            (
                "lookalike_radius_m",
                std::slice::from_ref(&self.lookalike_radius_m),
            ),
            (
                "drift_distance_scale_m",
                std::slice::from_ref(&self.drift_distance_scale_m),
            ),
            ("score_radius_m", std::slice::from_ref(&self.score_radius_m)),
            ("score_noise", std::slice::from_ref(&self.score_noise)),
            (
                "distance_penalty",
                std::slice::from_ref(&self.distance_penalty),
            ),
            ("choice_noise", std::slice::from_ref(&self.choice_noise)),
            ("close_sigma_m", std::slice::from_ref(&self.close_sigma_m)),
            (
                "approach_sigma_deg",
                std::slice::from_ref(&self.approach_sigma_deg),
            ),
        ];
        for (name, v) in scales {
            if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
                return Err(bad(name, format!("{x} is not a finite value ≥ 0")));
            }
        }
        for (name, x) in [
            ("camera_radius_m", self.camera_radius_m),
            ("close_cap_m", self.close_cap_m),
            ("drift_distance_scale_m", self.drift_distance_scale_m),
            ("word_decay", self.word_decay),
        ] {
            if !(x.is_finite() && x > 0.0) {
                return Err(bad(name, format!("{x} is not a finite value > 0")));
            }
        }
        for (name, b) in [
            ("far_band_m", self.far_band_m),
            ("near_miss_m", self.near_miss_m),
            ("wander_m", self.wander_m),
        ] {
            if b[0] > b[1] {
                return Err(bad(
                    name,
                    format!("[{}, {}] is not an ordered band", b[0], b[1]),
                ));
            }
        }
        Ok(())
    }
}

impl Default for SimParams {
    /// The compiled-in file's values.
    fn default() -> Self {
        SimParamFile::default_file().params.values()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_compiled_in_file_parses_and_every_parameter_has_a_source() {
        let f = SimParamFile::parse(DEFAULT_FILE_TEXT, DEFAULT_FILE_NAME).unwrap();
        for (name, source, _) in f.params.sources() {
            assert!(source.len() > 10, "{name}: source too short: {source:?}");
        }
    }

    #[test]
    fn a_file_round_trips_through_toml() {
        let f = SimParamFile::default_file();
        let again = SimParamFile::parse(&f.to_toml(), "round-trip").unwrap();
        assert_eq!(*f, again);
        assert_eq!(f.view(), Stage2View::Camera);
        let text = f.to_toml();
        assert!(
            text.contains("[stage2_view]") && text.contains("value = \"camera\""),
            "{text}"
        );
        // Without `[stage2_view]` (the disc file's shape), as written and read back.
        let mut disc = f.clone();
        disc.stage2_view = None;
        let text = disc.to_toml();
        assert!(!text.contains("[stage2_view]"), "{text}");
        let again = SimParamFile::parse(&text, "round-trip").unwrap();
        assert_eq!(again, disc);
        assert_eq!(again.view(), Stage2View::Disc);
    }

    #[test]
    fn bad_files_are_refused_naming_the_parameter() {
        let f = SimParamFile::default_file().clone();
        let mut bad = f.clone();
        bad.params.p_close_stop.value = [1.5, 0.4];
        let e = SimParamFile::parse(&bad.to_toml(), "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.toml") && e.contains("p_close_stop") && e.contains("1.5"),
            "{e}"
        );
        let mut bad = f.clone();
        bad.params.near_miss_m.source = " ".into();
        let e = SimParamFile::parse(&bad.to_toml(), "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("near_miss_m") && e.contains("no source"), "{e}");
        let text = f.to_toml().replace("sim-hett/2", "sim-hett/1");
        let e = SimParamFile::parse(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sim-hett/1"), "{e}");
        let refused = |text: &str| SimParamFile::parse(text, "x.toml").unwrap_err().to_string();
        let e = refused(&f.to_toml().replacen(
            "[params.word_decay]",
            "[params.typo]\nvalue = 1\nsource = \"x\"\n[params.word_decay]",
            1,
        ));
        assert!(e.contains("x.toml") && e.contains("typo"), "{e}");
        // The default file has a view of its own: the table is appended to one without it.
        let mut viewless = f.clone();
        viewless.stage2_view = None;
        let view = |value: &str, source: &str| {
            format!(
                "{}\n[stage2_view]\nvalue = \"{value}\"\nsource = \"{source}\"\n",
                viewless.to_toml()
            )
        };
        let e = refused(&view("camera", " "));
        assert!(e.contains("stage2_view") && e.contains("no source"), "{e}");
        let e = refused(&view("fisheye", "x"));
        assert!(e.contains("x.toml") && e.contains("fisheye"), "{e}");
    }
}
