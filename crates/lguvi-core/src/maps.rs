//! The 40 SensatUrban maps CityNav annotates: bounds and ground levels (copied verbatim from
//! CityNav's `mapdata.py`, see `data/citynav_map_meta.json`) and the seen / unseen scene lists
//! (CityRefer's `sensaturban_*.txt`, with CityNav's four validation-unseen maps).

use std::collections::BTreeMap;
use std::sync::OnceLock;

use crate::model::{MapMeta, SceneSplit, Split};

const MAP_META_JSON: &str = include_str!("../data/citynav_map_meta.json");
const VAL_TEST_MAPS: &str =
    include_str!("../data/cityrefer_balance_split/sensaturban_val_test.txt");

/// CityNav's validation-unseen maps (a subset of CityRefer's val_val list; the other two maps of
/// that list are seen in CityNav).
pub const VAL_UNSEEN_MAPS: [&str; 4] = [
    "birmingham_block_5",
    "cambridge_block_2",
    "cambridge_block_3",
    "cambridge_block_10",
];

/// Flight altitude of HETT-style evaluation, metres above ground level.
pub const FLIGHT_ALTITUDE_AGL_M: f64 = 50.0;

fn parse_meta() -> BTreeMap<String, MapMeta> {
    #[derive(serde::Deserialize)]
    struct File {
        maps: BTreeMap<String, MapMeta>,
    }
    // The file is compiled in and checked by `tests::all_forty_maps`; a parse failure here is a
    // build defect, not an input error.
    #[allow(clippy::expect_used)]
    let file: File = serde_json::from_str(MAP_META_JSON).expect("embedded map metadata parses");
    file.maps
}

/// All 40 maps, by name.
pub fn map_meta() -> &'static BTreeMap<String, MapMeta> {
    static META: OnceLock<BTreeMap<String, MapMeta>> = OnceLock::new();
    META.get_or_init(parse_meta)
}

pub fn meta(map_name: &str) -> Option<&'static MapMeta> {
    map_meta().get(map_name)
}

/// The scene list a map belongs to. Maps outside CityNav's 34 annotated ones return `None`.
pub fn scene_split(map_name: &str) -> Option<SceneSplit> {
    if VAL_UNSEEN_MAPS.contains(&map_name) {
        return Some(SceneSplit::ValUnseen);
    }
    if VAL_TEST_MAPS.lines().any(|l| l.trim() == map_name) {
        return Some(SceneSplit::TestUnseen);
    }
    if seen_maps().contains(&map_name) {
        return Some(SceneSplit::Seen);
    }
    None
}

/// The 24 seen maps: CityRefer's 22 train maps plus the two val_val maps CityNav keeps seen.
pub fn seen_maps() -> &'static [&'static str] {
    &[
        "birmingham_block_1",
        "birmingham_block_3",
        "birmingham_block_4",
        "birmingham_block_7",
        "birmingham_block_9",
        "birmingham_block_10",
        "birmingham_block_11",
        "birmingham_block_13",
        "cambridge_block_4",
        "cambridge_block_6",
        "cambridge_block_7",
        "cambridge_block_9",
        "cambridge_block_12",
        "cambridge_block_13",
        "cambridge_block_17",
        "cambridge_block_18",
        "cambridge_block_19",
        "cambridge_block_20",
        "cambridge_block_23",
        "cambridge_block_25",
        "cambridge_block_28",
        "cambridge_block_33",
        "birmingham_block_12",
        "cambridge_block_21",
    ]
}

/// The maps a split's episodes live on, in a fixed order.
pub fn maps_for_split(split: Split) -> Vec<&'static str> {
    let wanted = match split {
        Split::TrainSeen | Split::ValSeen => SceneSplit::Seen,
        Split::ValUnseen => SceneSplit::ValUnseen,
        Split::TestUnseen => SceneSplit::TestUnseen,
    };
    map_meta()
        .keys()
        .map(String::as_str)
        .filter(|m| scene_split(m) == Some(wanted))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_forty_maps() {
        assert_eq!(map_meta().len(), 40);
        let b5 = meta("birmingham_block_5").map(|m| m.bounds);
        assert!(b5.is_some());
    }

    #[test]
    fn citynav_scene_lists() {
        assert_eq!(maps_for_split(Split::TrainSeen).len(), 24);
        assert_eq!(maps_for_split(Split::ValUnseen).len(), 4);
        assert_eq!(maps_for_split(Split::TestUnseen).len(), 6);
        for m in seen_maps() {
            assert!(meta(m).is_some(), "{m} has metadata");
        }
        assert_eq!(scene_split("cambridge_block_27"), None);
    }
}
