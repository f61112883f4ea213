//! The data model shared by the loaders, the generator, the builder and the metrics.
//!
//! Types here mirror the real CityNav/CityRefer layout (SPEC §2.1) after validation: every
//! coordinate is finite, every episode names an object that exists in its scene. Raw, possibly
//! dirty input never reaches these types; `loader` is the only way in.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

/// The four CityRefer object categories LG-UVI evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum ObjectType {
    Building,
    Car,
    Ground,
    Parking,
}

impl ObjectType {
    pub const ALL: [ObjectType; 4] = [
        ObjectType::Building,
        ObjectType::Car,
        ObjectType::Ground,
        ObjectType::Parking,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            ObjectType::Building => "Building",
            ObjectType::Car => "Car",
            ObjectType::Ground => "Ground",
            ObjectType::Parking => "Parking",
        }
    }

    pub fn parse(s: &str) -> Option<ObjectType> {
        match s {
            "Building" => Some(ObjectType::Building),
            "Car" => Some(ObjectType::Car),
            "Ground" => Some(ObjectType::Ground),
            "Parking" => Some(ObjectType::Parking),
            _ => None,
        }
    }

    /// Cars are inspected from a disc around their centre; the others from a buffer of
    /// their footprint contour.
    pub fn is_region(self) -> bool {
        !matches!(self, ObjectType::Car)
    }
}

impl fmt::Display for ObjectType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// CityNav's four evaluation splits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    TrainSeen,
    ValSeen,
    ValUnseen,
    TestUnseen,
}

impl Split {
    pub const ALL: [Split; 4] = [
        Split::TrainSeen,
        Split::ValSeen,
        Split::ValUnseen,
        Split::TestUnseen,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Split::TrainSeen => "train_seen",
            Split::ValSeen => "val_seen",
            Split::ValUnseen => "val_unseen",
            Split::TestUnseen => "test_unseen",
        }
    }

    pub fn parse(s: &str) -> Option<Split> {
        Split::ALL.into_iter().find(|sp| sp.as_str() == s)
    }

    /// The paper's split sizes (Table 1), the `--scale 1` target of the generator.
    pub fn paper_episodes(self) -> usize {
        match self {
            Split::TrainSeen => 21_878,
            Split::ValSeen => 2_470,
            Split::ValUnseen => 2_697,
            Split::TestUnseen => 5_281,
        }
    }

    pub fn file_name(self) -> String {
        format!("citynav_{}.json", self.as_str())
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An object of a CityRefer scene (one SensatUrban map block).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    pub id: i64,
    /// OSM landmark name, "" when the object has none.
    pub name: String,
    pub object_type: ObjectType,
    /// Object centre in the SensatUrban local frame, metres.
    pub position: [f64; 3],
    /// Axis-aligned box size, metres.
    pub dimension: [f64; 3],
    pub descriptions: Vec<String>,
    /// 2-D footprint as read (open ring). The builder repairs it when invalid.
    pub contour: Vec<[f64; 2]>,
}

/// All objects of one map, sorted by id.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub map_name: String,
    pub objects: Vec<SceneObject>,
}

impl Scene {
    pub fn new(map_name: String, mut objects: Vec<SceneObject>) -> Scene {
        objects.sort_by_key(|o| o.id);
        Scene { map_name, objects }
    }

    pub fn get(&self, id: i64) -> Option<&SceneObject> {
        self.objects
            .binary_search_by_key(&id, |o| o.id)
            .ok()
            .map(|i| &self.objects[i])
    }
}

/// (map_name, object_id, desc_id): CityNav's episode key.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct EpisodeId {
    pub map_name: String,
    pub object_id: i64,
    pub desc_id: i64,
}

impl EpisodeId {
    /// Parses the Python tuple repr other tools key their result files with,
    /// e.g. `('birmingham_block_5', 1, 1)` (single or double quotes, optional spaces).
    pub fn parse_tuple_repr(s: &str) -> Option<EpisodeId> {
        let inner = s.trim().strip_prefix('(')?.strip_suffix(')')?;
        let mut parts = inner.splitn(3, ',');
        let map = parts.next()?.trim();
        let object_id = parts.next()?.trim().parse().ok()?;
        let desc_id = parts
            .next()?
            .trim()
            .trim_end_matches(',')
            .trim()
            .parse()
            .ok()?;
        let map_name = map
            .strip_prefix('\'')
            .and_then(|m| m.strip_suffix('\''))
            .or_else(|| map.strip_prefix('"').and_then(|m| m.strip_suffix('"')))?;
        if map_name.is_empty() {
            return None;
        }
        Some(EpisodeId {
            map_name: map_name.to_string(),
            object_id,
            desc_id,
        })
    }
}

/// Written as the Python tuple repr, so ids round-trip with CityNav/HETT tooling.
impl fmt::Display for EpisodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "('{}', {}, {})",
            self.map_name, self.object_id, self.desc_id
        )
    }
}

impl Serialize for EpisodeId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for EpisodeId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        EpisodeId::parse_tuple_repr(&s)
            .ok_or_else(|| serde::de::Error::custom(format!("not an episode tuple repr: {s:?}")))
    }
}

/// A pose of a flown or recorded trajectory. `yaw_rad` is derived from the direction vector
/// when the record uses the 6-tuple `[x, y, z, dx, dy, dz]` form.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub xyz: [f64; 3],
    pub yaw_rad: f64,
    pub pitch_rad: f64,
}

impl Pose {
    pub fn xy(&self) -> [f64; 2] {
        [self.xyz[0], self.xyz[1]]
    }
}

/// One validated CityNav episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub id: EpisodeId,
    pub split: Split,
    pub area: String,
    pub block: String,
    /// The text the agent is given (record's `descriptions[0]` by default).
    pub instruction: String,
    /// The human (teacher) flight, first pose = start pose.
    pub trajectory: Vec<Pose>,
    pub marker_positions: Vec<[f64; 3]>,
    /// Last of `target_positions`: the target object's centre.
    pub target_position: [f64; 3],
    pub total_score: f64,
    pub dist_marker_to_target: f64,
    pub dist_start_to_target: Option<f64>,
    /// Index of the record in its split file.
    pub record_index: usize,
}

impl Episode {
    pub fn start_pose(&self) -> &Pose {
        // The loader refuses records with an empty trajectory.
        &self.trajectory[0]
    }
}

/// Ground level and bounds of one SensatUrban map (CityNav's `mapdata.py`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MapMeta {
    pub ground_level_m: f64,
    /// [x_min, y_min, x_max, y_max]
    pub bounds: [f64; 4],
}

/// Which CityRefer/CityNav scene list a map belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneSplit {
    /// 24 maps: train_seen and val_seen episodes.
    Seen,
    /// CityNav's 4 validation-unseen maps.
    ValUnseen,
    /// The 6 test-unseen maps (CityRefer's val_test list).
    TestUnseen,
}

/// A loaded dataset: scenes and the episodes of each split that passed validation.
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    pub scenes: BTreeMap<String, Scene>,
    pub splits: BTreeMap<Split, SplitEpisodes>,
    /// `processed_descriptions.json` when present: map → object id → parsed descriptions.
    pub processed_descriptions: Option<BTreeMap<String, BTreeMap<i64, Vec<ProcessedDescription>>>>,
    /// sha256 over the dataset files read, hex; recorded in every result file.
    pub data_hash: String,
    /// Where it came from: a directory path, or `embedded(seed=…, scale=…)`.
    pub source: String,
    /// Problems with objects.json and processed_descriptions.json records (skipped entries), in
    /// file order; each names its file.
    pub object_issues: Vec<RecordIssue>,
}

/// Episodes of one split and the accounting of how they were obtained.
#[derive(Debug, Clone, Default)]
pub struct SplitEpisodes {
    pub episodes: Vec<Episode>,
    /// Records in the split file.
    pub records_read: usize,
    /// Dropped by CityNav's marker filter (`dist_marker_to_target > 30` m).
    pub marker_filtered: usize,
    /// Malformed records skipped (only with the skip policy), with the reason for each.
    pub issues: Vec<RecordIssue>,
}

/// A malformed or inconsistent input record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RecordIssue {
    pub file: String,
    /// Record index in the file (array index, or object order for keyed maps).
    pub index: usize,
    /// Key of the record when the file is keyed (objects.json: `map/id`).
    pub key: Option<String>,
    /// JSON path of the offending field, e.g. `trajectory[3][1]`.
    pub field: String,
    pub reason: String,
}

impl fmt::Display for RecordIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "record {}", self.index)?;
        if let Some(k) = &self.key {
            write!(f, " (`{}`)", one_line(k))?;
        }
        write!(
            f,
            ", field `{}`: {}: {}",
            one_line(&self.field),
            one_line(&self.reason),
            self.file
        )
    }
}

/// `s` with its control characters (newlines included) escaped as Rust writes them (`\n`,
/// `\u{0}`), so that text taken from an input file — a key, a field name, a parser message
/// quoting either — cannot break a one-line error message. Other text is returned as is.
pub fn one_line(s: &str) -> std::borrow::Cow<'_, str> {
    if !s.chars().any(char::is_control) {
        return std::borrow::Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    std::borrow::Cow::Owned(out)
}

/// One entry of `processed_descriptions.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessedDescription {
    pub target: String,
    #[serde(default)]
    pub landmarks: Vec<String>,
    #[serde(default)]
    pub surroundings: Vec<String>,
}

/// 2-D Euclidean distance, as `sqrt(dx*dx + dy*dy)`: libm's `hypot` costs several times more
/// and rounds differently, and the Python reference uses these exact IEEE operations.
#[inline]
pub fn xy_distance_m(a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

/// 3-D Euclidean distance.
#[inline]
pub fn xyz_distance_m(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// The largest coordinate magnitude the tools accept, in metres: 10,000 km from a scene's
/// origin (a UTM northing is below 1e7 m; CityNav's map metadata stays within about 2.2 km).
/// A larger value is an input error, not a figure: squared distances of such points overflow to
/// infinity, and a result file could not carry them (JSON has no infinity).
pub const MAX_COORD_M: f64 = 1.0e7;

/// Why a finite coordinate is refused, or `None` when it is within [`MAX_COORD_M`].
pub fn coord_out_of_range(v: f64) -> Option<String> {
    (v.abs() > MAX_COORD_M)
        .then(|| format!("coordinate {v:e} is beyond ±1e7 m (10,000 km from the scene origin)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Found by fuzzing (fuzz/regressions/objects_json/control_chars_*): a key or field name
    /// with an escaped newline (`"a\\nb"`) put a raw newline into the one-line message.
    #[test]
    fn issue_lines_escape_control_characters() {
        let i = RecordIssue {
            file: "f.json".into(),
            index: 3,
            key: Some("m\n/1".into()),
            field: "na\u{0}me".into(),
            reason: "unknown field `a\tb`".into(),
        };
        assert_eq!(
            i.to_string(),
            "record 3 (`m\\n/1`), field `na\\u{0}me`: unknown field `a\\tb`: f.json"
        );
        assert!(matches!(
            one_line("('m', 1, 0)"),
            std::borrow::Cow::Borrowed(_)
        ));
    }

    #[test]
    fn tuple_repr_round_trips() {
        let id = EpisodeId {
            map_name: "birmingham_block_5".into(),
            object_id: 1,
            desc_id: 1,
        };
        assert_eq!(id.to_string(), "('birmingham_block_5', 1, 1)");
        assert_eq!(
            EpisodeId::parse_tuple_repr(&id.to_string()),
            Some(id.clone())
        );
        assert_eq!(
            EpisodeId::parse_tuple_repr("(\"birmingham_block_5\",1,1)"),
            Some(id)
        );
        assert_eq!(EpisodeId::parse_tuple_repr("('x', 1)"), None);
        assert_eq!(EpisodeId::parse_tuple_repr("('', 1, 2)"), None);
        assert_eq!(EpisodeId::parse_tuple_repr("('m', a, 2)"), None);
    }
}
