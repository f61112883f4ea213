//! The words of a description: category nouns and aliases, attribute adjectives, short phrases
//! naming neighbours, compass directions.

use crate::model::ObjectType;
use crate::rng::Rng;

use super::layout::LObj;
use crate::geometry::P2;

/// Every word the generator uses for a category, as whole lowercase words. A description
/// "mentions a category" when any of its words is one of these.
pub const CATEGORY_WORDS: [&str; 34] = [
    "car",
    "cars",
    "vehicle",
    "vehicles",
    "sedan",
    "sedans",
    "hatchback",
    "van",
    "vans",
    "truck",
    "trucks",
    "suv",
    "building",
    "buildings",
    "house",
    "houses",
    "tower",
    "towers",
    "block",
    "blocks",
    "office",
    "parking",
    "lawn",
    "lawns",
    "field",
    "fields",
    "grass",
    "square",
    "squares",
    "ground",
    "grounds",
    "pitch",
    "pitches",
    "park",
];

pub fn mentions_category(text: &str) -> bool {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .any(|w| CATEGORY_WORDS.contains(&w.to_lowercase().as_str()))
}

pub(super) fn dist(a: P2, b: P2) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

pub(super) fn pick<'s>(rng: &mut Rng, items: &[&'s str]) -> &'s str {
    rng.pick(items).copied().unwrap_or("")
}

pub(super) fn weighted_index(rng: &mut Rng, w: &[f64]) -> usize {
    let total: f64 = w.iter().sum();
    let mut u = rng.f64() * total;
    for (i, &x) in w.iter().enumerate() {
        if u < x {
            return i;
        }
        u -= x;
    }
    w.len().saturating_sub(1)
}

pub(super) fn article(phrase: &str) -> &'static str {
    let first = phrase.chars().next().unwrap_or('x').to_ascii_lowercase();
    if "aeiou".contains(first) || phrase.starts_with("L-") || phrase.starts_with("SUV") {
        "an"
    } else {
        "a"
    }
}

pub(super) fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

/// Compass direction of `to` seen from `from` (x east, y north).
pub fn compass(from: P2, to: P2) -> &'static str {
    let a = (to[1] - from[1]).atan2(to[0] - from[0]).to_degrees();
    let sector = (((a + 360.0 + 22.5) % 360.0) / 45.0) as usize;
    [
        "east",
        "north-east",
        "north",
        "north-west",
        "west",
        "south-west",
        "south",
        "south-east",
    ][sector.min(7)]
}

pub(super) fn attr<'o>(o: &'o LObj, k: &str) -> &'o str {
    o.attrs.get(k).copied().unwrap_or("")
}

pub(super) fn body_word(b: &str) -> &str {
    if b == "SUV" { "SUV" } else { b }
}

pub(super) fn ground_nouns(kind: &str) -> &'static [&'static str] {
    match kind {
        "lawn" => &["lawn", "grass area", "open ground"],
        "field" => &["field", "grass area", "open ground"],
        "pitch" => &["playing field", "sports pitch", "open ground"],
        _ => &["open square", "square", "open ground"],
    }
}

/// Short phrase naming a neighbour (used after "the", or bare for a named building).
pub(super) fn short_phrase(o: &LObj, rng: &mut Rng) -> (String, bool) {
    if !o.name.is_empty() {
        return (o.name.clone(), true);
    }
    let s = match o.kind {
        ObjectType::Car => {
            let noun = if rng.bernoulli(0.4) {
                body_word(attr(o, "body"))
            } else {
                "car"
            };
            format!("{} {noun}", attr(o, "colour"))
        }
        ObjectType::Building => format!(
            "{} {}",
            attr(o, "colour"),
            pick(rng, &["building", "building", "house"])
        ),
        ObjectType::Parking => pick(rng, &["parking lot", "car park"]).to_string(),
        ObjectType::Ground => ground_nouns(attr(o, "kind"))[0].to_string(),
    };
    (s, false)
}

pub(super) fn with_the(p: &(String, bool)) -> String {
    if p.1 {
        p.0.clone()
    } else {
        format!("the {}", p.0)
    }
}

/// Attribute slots per type and their weights.
pub(super) fn slots(kind: ObjectType) -> &'static [(&'static str, f64)] {
    match kind {
        ObjectType::Car => &[("colour", 0.5), ("size", 0.25), ("body", 0.25)],
        ObjectType::Building => &[
            ("colour", 0.4),
            ("size", 0.25),
            ("roof", 0.2),
            ("shape", 0.15),
        ],
        ObjectType::Parking => &[("surface", 0.45), ("size", 0.35), ("cover", 0.2)],
        ObjectType::Ground => &[("size", 0.6), ("surface", 0.4)],
    }
}

pub(super) fn choose_slots(
    kind: ObjectType,
    rng: &mut Rng,
    allowed: impl Fn(&str) -> bool,
) -> Vec<&'static str> {
    let mut pool: Vec<(&'static str, f64)> = slots(kind)
        .iter()
        .copied()
        .filter(|(k, _)| allowed(k))
        .collect();
    let want = if rng.bernoulli(0.5) { 1 } else { 2 };
    let mut out = Vec::new();
    while out.len() < want && !pool.is_empty() {
        let w: Vec<f64> = pool.iter().map(|x| x.1).collect();
        out.push(pool.remove(weighted_index(rng, &w)).0);
    }
    out
}

/// The target's noun phrase with its category word: "large white building with a flat roof".
pub(super) fn target_phrase(o: &LObj, rng: &mut Rng) -> String {
    let chosen = choose_slots(o.kind, rng, |_| true);
    let has = |k: &str| chosen.contains(&k);
    let mut adjs: Vec<&str> = Vec::new();
    let mut suffix = String::new();
    let noun: &str = match o.kind {
        ObjectType::Car => {
            if has("body") {
                body_word(attr(o, "body"))
            } else {
                pick(rng, &["car", "car", "vehicle"])
            }
        }
        ObjectType::Building => {
            if o.height > 22.0 && rng.bernoulli(0.5) {
                "tower"
            } else {
                pick(
                    rng,
                    &["building", "building", "house", "block", "office building"],
                )
            }
        }
        ObjectType::Parking => pick(rng, &["parking lot", "car park", "parking area"]),
        ObjectType::Ground => pick(rng, ground_nouns(attr(o, "kind"))),
    };
    if has("size") {
        adjs.push(size_word(attr(o, "size")));
    }
    if has("shape") {
        adjs.push(attr(o, "shape"));
    }
    if has("cover") {
        adjs.push(if attr(o, "cover") == "covered" {
            "covered"
        } else {
            "open-air"
        });
    }
    if has("colour") {
        adjs.push(attr(o, "colour"));
    }
    if has("surface") && !noun.contains(attr(o, "surface")) {
        adjs.push(attr(o, "surface"));
    }
    if has("roof") {
        suffix = format!(" with a {} roof", attr(o, "roof"));
    }
    if adjs.is_empty() && suffix.is_empty() {
        adjs.push(size_word(attr(o, "size")));
    }
    let mut s = adjs.join(" ");
    if !s.is_empty() {
        s.push(' ');
    }
    s + noun + &suffix
}

/// Adjectives that carry no category word ("large", "white", "L-shaped", "covered").
pub(super) fn plain_adjectives(o: &LObj, rng: &mut Rng) -> Vec<&'static str> {
    let ok = |k: &str| match k {
        "size" | "colour" | "shape" => true,
        "surface" => !matches!(o.attrs.get("surface"), Some(&"grass")),
        "cover" => matches!(o.attrs.get("cover"), Some(&"covered")),
        _ => false,
    };
    let chosen = choose_slots(o.kind, rng, ok);
    // English adjective order: size, shape, colour, material.
    let mut v: Vec<&'static str> = ["size", "shape", "cover", "colour", "surface"]
        .iter()
        .filter(|k| chosen.contains(k))
        .filter_map(|k| o.attrs.get(k).copied())
        .map(size_word)
        .collect();
    if v.is_empty() {
        v.extend(o.attrs.get("size").copied().map(size_word));
    }
    v
}

/// How a size class reads in a sentence ("medium" alone reads oddly).
pub(super) fn size_word(v: &str) -> &str {
    if v == "medium" { "medium-sized" } else { v }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn category_detection() {
        assert!(mentions_category(
            "The white Car next to St Chad's Cathedral."
        ));
        assert!(mentions_category("a large open square"));
        assert!(mentions_category("Find the red SUV"));
        assert!(!mentions_category(
            "The target is white and sits near Selly Oak Library."
        ));
        assert!(!mentions_category(
            "It is large, in the north-east part of the map."
        ));
        assert!(!mentions_category("The L-shaped one with a pitched roof"));
    }

    #[test]
    fn compass_points() {
        assert_eq!(compass([0.0, 0.0], [0.0, 10.0]), "north");
        assert_eq!(compass([0.0, 0.0], [10.0, 0.1]), "east");
        assert_eq!(compass([0.0, 0.0], [-10.0, -10.0]), "south-west");
        assert_eq!(article("L-shaped building"), "an");
        assert_eq!(article("white car"), "a");
        assert_eq!(article("open square"), "an");
    }
}
