//! The simulated backbone's own reading of an instruction: a bag of words with attention that
//! decays along the sentence, as a CLIP-like text encoder pools its tokens. It does not use
//! RACO's instruction parser (a real backbone has its own text encoder).

use std::collections::BTreeMap;

use lguvi_core::model::ObjectType;
use lguvi_core::synth::APPEARANCE_DIM;

/// The generator's category nouns, per type (the words `lguvi_core::synth::phrases` uses).
pub const TYPE_WORDS: [(ObjectType, &[&str]); 4] = [
    (
        ObjectType::Car,
        &[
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
        ],
    ),
    (
        ObjectType::Building,
        &[
            "building",
            "buildings",
            "house",
            "houses",
            "tower",
            "towers",
            "block",
            "blocks",
            "office",
        ],
    ),
    (ObjectType::Parking, &["parking"]),
    (
        ObjectType::Ground,
        &[
            "lawn", "lawns", "field", "fields", "grass", "square", "squares", "ground", "grounds",
            "pitch", "pitches", "park",
        ],
    ),
];

/// Lowercase words: runs of letters, digits and hyphens.
pub fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !(c.is_alphanumeric() || c == '-'))
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

/// The surface words of an attribute value (how the generator writes it).
pub fn surface_words(name: &str, value: &str) -> Vec<String> {
    let v = value.to_lowercase();
    let w: Vec<&str> = match (name, v.as_str()) {
        ("size", "medium") => vec!["medium-sized", "medium"],
        ("cover", "open") => vec!["open-air"],
        ("kind", "pitch") => vec!["pitch", "playing"],
        ("kind", "square") => vec!["square"],
        _ => vec![],
    };
    if w.is_empty() {
        vec![v]
    } else {
        w.into_iter().map(str::to_string).collect()
    }
}

/// The world's feature directions, by the word that names them.
#[derive(Debug, Clone, Default)]
pub struct Lexicon {
    /// word → the directions it names (an attribute value's, a type's).
    by_word: BTreeMap<String, Vec<[f64; APPEARANCE_DIM]>>,
}

impl Lexicon {
    pub fn new(
        attributes: &[(String, String, [f64; APPEARANCE_DIM])],
        types: &BTreeMap<ObjectType, [f64; APPEARANCE_DIM]>,
    ) -> Self {
        let mut lex = Lexicon::default();
        for (name, value, d) in attributes {
            for w in surface_words(name, value) {
                lex.by_word.entry(w).or_default().push(*d);
            }
        }
        for (t, ws) in TYPE_WORDS {
            if let Some(d) = types.get(&t) {
                for w in ws {
                    lex.by_word.entry((*w).to_string()).or_default().push(*d);
                }
            }
        }
        lex
    }

    pub fn is_empty(&self) -> bool {
        self.by_word.is_empty()
    }

    /// The unit text feature: Σ_i exp(−i / decay) · (directions named by word i), normalised.
    /// `None` when no word names a direction.
    pub fn encode(&self, text: &str, decay: f64) -> Option<[f64; APPEARANCE_DIM]> {
        let mut s = [0.0; APPEARANCE_DIM];
        let mut any = false;
        for (i, w) in words(text).iter().enumerate() {
            if let Some(ds) = self.by_word.get(w) {
                let weight = (-(i as f64) / decay).exp();
                for d in ds {
                    s.iter_mut().zip(d).for_each(|(a, b)| *a += weight * b);
                }
                any = true;
            }
        }
        let n = s.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !any || n < 1e-12 {
            return None;
        }
        s.iter_mut().for_each(|x| *x /= n);
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_are_lowercase_runs() {
        assert_eq!(
            words("The L-shaped house, near Sparkbrook's hall."),
            [
                "the",
                "l-shaped",
                "house",
                "near",
                "sparkbrook",
                "s",
                "hall"
            ]
        );
    }

    #[test]
    fn earlier_words_weigh_more() {
        let mut a = [0.0; APPEARANCE_DIM];
        a[0] = 1.0;
        let mut b = [0.0; APPEARANCE_DIM];
        b[1] = 1.0;
        let lex = Lexicon::new(
            &[
                ("colour".into(), "red".into(), a),
                ("colour".into(), "white".into(), b),
            ],
            &BTreeMap::new(),
        );
        let t = lex.encode("a red car next to a white one", 6.0).unwrap();
        assert!(t[0] > t[1] && t[1] > 0.0, "{t:?}");
        assert!(lex.encode("nothing named here", 6.0).is_none());
    }
}
