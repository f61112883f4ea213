//! The raw shape of one `citynav_{split}.json` record, as serde reads it, shared by the
//! episode reader (`episodes`) and its fast path (`fast`), so that neither imports the other.

use std::fmt;

use serde::Deserialize;
use serde::de::{self, Deserializer, Visitor};

use super::records::{Coords, Finite, First, FirstString};

/// CityNav's `block`: `5`, `"5"` or `"block_5"`, kept as the bare string `"5"`.
pub(super) struct Block(pub(super) String);

impl<'de> Deserialize<'de> for Block {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Block;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a block number (integer or string)")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Block, E> {
                // `"13 "` used to be read as block 13: a value is used as written or refused.
                if v.trim() != v {
                    return Err(E::custom(format!(
                        "block `{v}` has leading or trailing spaces"
                    )));
                }
                let v = v.strip_prefix("block_").unwrap_or(v);
                if v.is_empty() {
                    return Err(E::custom("empty block"));
                }
                Ok(Block(v.to_string()))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Block, E> {
                Ok(Block(v.to_string()))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Block, E> {
                Ok(Block(v.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Deserialize)]
#[serde(expecting = "an episode record (a JSON object)")]
pub(super) struct RawEpisode {
    pub(super) area: String,
    pub(super) block: Block,
    /// Only the first id is used (every one is still read as an integer).
    pub(super) object_ids: First<i64>,
    pub(super) ann_ids: First<i64>,
    /// Only the first is used (every one is still read as a string).
    #[serde(default)]
    pub(super) descriptions: Option<FirstString>,
    /// Poses read without a list per pose; one of another length than 5 or 6 is reported after
    /// the record parsed.
    pub(super) trajectory: Vec<Coords<6>>,
    pub(super) marker_positions: Vec<Coords<3>>,
    pub(super) target_positions: Vec<Coords<3>>,
    pub(super) total_score: Finite,
    pub(super) dist_marker_to_target: Finite,
    pub(super) split: String,
    /// Absent or `null` → `None`.
    #[serde(default)]
    pub(super) dist_start_to_target: Option<Finite>,
}
