//! Every variant of SPEC §5 behind one flag ([`Variant`]) and what it turns on ([`Plan`]):
//! which corrections act, which terminal treatment, whether anchors are type-filtered, and
//! whether the model-free nearest-type heuristic stands in for the learned pre-stage.

use std::fmt;
use std::str::FromStr;

use serde::Serialize;

use crate::executor::MAX_ACTIONS;
use crate::models::ModelName;
use crate::names::{UnknownName, parse_name};
use crate::stages::terminal::TerminalMode;

/// Every variant of SPEC §5 behind one flag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    Base,
    PreOnly,
    BoundaryOnly,
    PreBoundary,
    Full,
    FullNoTypeFilter,
    TerminalNone,
    ActionLen21,
    Fixed5m,
    ScaleAdaptive,
    NearestType,
    NearestTypeGeometryTerminal,
    /// `full` followed by the object-level confirmation stage (issue 16).
    FullConfirm,
}

/// What a variant turns on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// Stage 1 flies to the accepted pre-stage anchor a*.
    pub pre: bool,
    /// The boundary replan flies when the gate fires.
    pub boundary: bool,
    pub terminal: TerminalMode,
    /// A_run(g0, ĉ) puts type-compatible anchors first (off: `full-no-type-filter`).
    pub type_filter: bool,
    /// The nearest-type heuristic takes the pre-stage's place (no models).
    pub nearest_type: bool,
    /// The confirmation stage runs after the terminal step (`full+confirm`).
    pub confirm: bool,
}

impl Plan {
    /// Whether an accepted pre-stage anchor becomes Stage 1's goal (learned or heuristic).
    pub fn pre_acts(self) -> bool {
        self.pre || self.nearest_type
    }

    /// The episode's action budget: 20, or 21 for the `action-len-21` ablation.
    pub fn max_actions(self) -> usize {
        if self.terminal == TerminalMode::ActionLen21 {
            MAX_ACTIONS + 1
        } else {
            MAX_ACTIONS
        }
    }
}

impl Variant {
    pub const ALL: [Variant; 13] = [
        Variant::Base,
        Variant::PreOnly,
        Variant::BoundaryOnly,
        Variant::PreBoundary,
        Variant::Full,
        Variant::FullNoTypeFilter,
        Variant::TerminalNone,
        Variant::ActionLen21,
        Variant::Fixed5m,
        Variant::ScaleAdaptive,
        Variant::NearestType,
        Variant::NearestTypeGeometryTerminal,
        Variant::FullConfirm,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Variant::Base => "base",
            Variant::PreOnly => "pre-only",
            Variant::BoundaryOnly => "boundary-only",
            Variant::PreBoundary => "pre+boundary",
            Variant::Full => "full",
            Variant::FullNoTypeFilter => "full-no-type-filter",
            Variant::TerminalNone => "terminal-none",
            Variant::ActionLen21 => "action-len-21",
            Variant::Fixed5m => "fixed-5m",
            Variant::ScaleAdaptive => "scale-adaptive",
            Variant::NearestType => "nearest-type",
            Variant::NearestTypeGeometryTerminal => "nearest-type+geometry-terminal",
            Variant::FullConfirm => "full+confirm",
        }
    }

    /// The variant named `s`, if any ([`FromStr`] says which names are valid).
    pub fn parse(s: &str) -> Option<Variant> {
        s.parse().ok()
    }

    pub fn plan(self) -> Plan {
        use TerminalMode as T;
        let (pre, boundary, terminal, type_filter, nearest_type) = match self {
            Variant::Base => (false, false, T::None, true, false),
            Variant::PreOnly => (true, false, T::None, true, false),
            Variant::BoundaryOnly => (false, true, T::None, true, false),
            Variant::PreBoundary | Variant::TerminalNone => (true, true, T::None, true, false),
            Variant::Full | Variant::ScaleAdaptive | Variant::FullConfirm => {
                (true, true, T::ScaleAdaptive, true, false)
            }
            Variant::FullNoTypeFilter => (true, true, T::ScaleAdaptive, false, false),
            Variant::ActionLen21 => (true, true, T::ActionLen21, true, false),
            Variant::Fixed5m => (true, true, T::Fixed5m, true, false),
            Variant::NearestType => (false, false, T::None, true, true),
            Variant::NearestTypeGeometryTerminal => (false, false, T::Geometry, true, true),
        };
        Plan {
            pre,
            boundary,
            terminal,
            type_filter,
            nearest_type,
            confirm: self == Variant::FullConfirm,
        }
    }

    /// The bundle models the variant acts on: the pre-stage gate and ranker when the pre-stage
    /// acts (and for the terminal refinement, whose anchor is the ranker's), the boundary gate
    /// and the selector when the boundary acts, the terminal scorer for the scale-adaptive
    /// terminal.
    pub fn required_models(self) -> Vec<&'static str> {
        let plan = self.plan();
        let mut out: Vec<ModelName> = Vec::new();
        if plan.nearest_type {
            return Vec::new();
        }
        if plan.pre || plan.terminal != TerminalMode::None {
            out.extend([ModelName::PreGate, ModelName::PreRanker]);
        }
        if plan.boundary {
            out.extend([ModelName::Selector, ModelName::BoundaryGate]);
        }
        if plan.terminal == TerminalMode::ScaleAdaptive {
            out.push(ModelName::Terminal);
        }
        if plan.confirm {
            out.push(ModelName::Confirm);
        }
        out.into_iter().map(ModelName::as_str).collect()
    }

    /// The models of [`Variant::required_models`] that `present` lacks (a partial bundle).
    pub fn missing_models(self, present: &[String]) -> Vec<&'static str> {
        self.required_models()
            .into_iter()
            .filter(|m| !present.iter().any(|p| p == m))
            .collect()
    }

    /// Whether the variant needs the learned models.
    pub fn needs_models(self) -> bool {
        !matches!(
            self,
            Variant::Base | Variant::NearestType | Variant::NearestTypeGeometryTerminal
        )
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Variant {
    type Err = UnknownName;

    fn from_str(s: &str) -> Result<Variant, UnknownName> {
        parse_name("variant", s, &Variant::ALL, Variant::as_str)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::MODEL_NAMES;

    #[test]
    fn every_model_variant_names_the_models_it_acts_on() {
        for v in Variant::ALL {
            assert_eq!(v.needs_models(), !v.required_models().is_empty(), "{v:?}");
        }
        let all: Vec<String> = MODEL_NAMES.iter().map(|s| s.to_string()).collect();
        assert!(Variant::Full.missing_models(&all).is_empty());
        assert!(Variant::FullConfirm.missing_models(&all).is_empty());
        let five: Vec<String> = all.iter().filter(|m| *m != "confirm").cloned().collect();
        assert!(Variant::Full.missing_models(&five).is_empty());
        assert_eq!(Variant::FullConfirm.missing_models(&five), vec!["confirm"]);
        let pre_only = vec!["pre_gate".to_string(), "pre_ranker".to_string()];
        assert!(Variant::PreOnly.missing_models(&pre_only).is_empty());
        assert_eq!(
            Variant::Full.missing_models(&pre_only),
            vec!["selector", "boundary_gate", "terminal"]
        );
    }

    #[test]
    fn variants_round_trip() {
        for v in Variant::ALL {
            assert_eq!(Variant::parse(v.as_str()), Some(v));
            assert_eq!(v.to_string().parse::<Variant>(), Ok(v));
        }
        assert!(!Variant::NearestType.needs_models());
        assert!(Variant::Full.needs_models());
    }

    #[test]
    fn an_unknown_variant_lists_the_valid_ones() {
        let e = "fulll".parse::<Variant>().unwrap_err();
        assert_eq!(e.given, "fulll");
        assert_eq!(e.valid.len(), Variant::ALL.len());
        assert_eq!(
            e.to_string(),
            "unknown variant `fulll` (base, pre-only, boundary-only, pre+boundary, full, \
             full-no-type-filter, terminal-none, action-len-21, fixed-5m, scale-adaptive, \
             nearest-type, nearest-type+geometry-terminal, full+confirm)"
        );
    }

    #[test]
    fn plans_budget_and_heuristics() {
        assert_eq!(Variant::ActionLen21.plan().max_actions(), MAX_ACTIONS + 1);
        assert_eq!(Variant::Full.plan().max_actions(), MAX_ACTIONS);
        assert!(Variant::NearestType.plan().pre_acts());
        assert!(!Variant::BoundaryOnly.plan().pre_acts());
        assert!(!Variant::FullNoTypeFilter.plan().type_filter);
    }
}
