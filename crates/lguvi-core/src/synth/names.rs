//! Invented but plausible OSM-like landmark names for Birmingham and Cambridge buildings.
//!
//! No name contains a category word or alias (building, house, tower, block, office, car, park,
//! field, square, ground, lawn, …), so a description that names a landmark but no category
//! stays category-free.

use crate::rng::Rng;

const BIRMINGHAM_PLACES: [&str; 20] = [
    "Selly Oak",
    "Edgbaston",
    "Digbeth",
    "Moseley",
    "Harborne",
    "Aston",
    "Handsworth",
    "Bournville",
    "Sparkbrook",
    "Small Heath",
    "Kings Heath",
    "Ladywood",
    "Hockley",
    "Deritend",
    "Balsall Heath",
    "Bristol Road",
    "Bordesley",
    "Nechells",
    "Erdington",
    "Stirchley",
];
const CAMBRIDGE_PLACES: [&str; 20] = [
    "Chesterton",
    "Trumpington",
    "Newnham",
    "Barnwell",
    "Girton",
    "Castle Hill",
    "Romsey",
    "Coleridge",
    "Cherry Hinton",
    "Arbury",
    "Mill Road",
    "Jesus Lane",
    "Regent Street",
    "Histon Road",
    "Grantchester",
    "Madingley",
    "Fen Ditton",
    "Abbey",
    "Queen Edith",
    "Newmarket Road",
];
const SUFFIXES: [&str; 24] = [
    "Library",
    "Methodist Church",
    "Baptist Chapel",
    "Community Centre",
    "Primary School",
    "Medical Centre",
    "Fire Station",
    "Police Station",
    "Leisure Centre",
    "Institute",
    "Museum",
    "Art Gallery",
    "Theatre",
    "Corn Exchange",
    "Arcade",
    "Mill",
    "Works",
    "Chambers",
    "Depot",
    "Health Centre",
    "Social Club",
    "Masonic Hall",
    "Village Hall",
    "Surgery",
];
const SAINTS: [&str; 12] = [
    "Chad", "Martin", "Philip", "Mary", "Andrew", "Bene't", "Botolph", "Giles", "Clement",
    "Edward", "Alban", "Columba",
];
const SAINT_SUFFIXES: [&str; 5] = ["Cathedral", "Church", "Chapel", "Primary School", "Hall"];
const PUBS: [&str; 12] = [
    "The Kings Arms",
    "The Red Lion",
    "The Eagle",
    "The Old Granary",
    "The Prince of Wales",
    "The Fountain Inn",
    "The Swan",
    "The Anchor",
    "The Plough",
    "The White Hart",
    "The Mitre",
    "The Bell Inn",
];

/// One candidate name for a building in `area` ("birmingham" or "cambridge").
pub fn landmark_name(area: &str, rng: &mut Rng) -> String {
    let places: &[&str] = if area == "cambridge" {
        &CAMBRIDGE_PLACES
    } else {
        &BIRMINGHAM_PLACES
    };
    let u = rng.f64();
    if u < 0.62 {
        let p = rng.pick(places).copied().unwrap_or("Aston");
        let s = rng.pick(&SUFFIXES).copied().unwrap_or("Library");
        format!("{p} {s}")
    } else if u < 0.87 {
        let saint = rng.pick(&SAINTS).copied().unwrap_or("Chad");
        let s = rng.pick(&SAINT_SUFFIXES).copied().unwrap_or("Church");
        format!("St {saint}'s {s}")
    } else {
        rng.pick(&PUBS).copied().unwrap_or("The Swan").to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::text::mentions_category;

    #[test]
    fn names_never_mention_a_category() {
        let mut rng = Rng::new(5);
        for i in 0..3000 {
            let n = landmark_name(
                if i % 2 == 0 {
                    "cambridge"
                } else {
                    "birmingham"
                },
                &mut rng,
            );
            assert!(!mentions_category(&n), "{n}");
            assert!(!n.is_empty());
        }
    }
}
