//! Object attributes and the noisy appearance vector that stands in for an image feature.
//!
//! # `lguvi_synth/object_appearance.json`
//! ```text
//! { map_name: { "<obj_id>": { "attributes": { name: value, ... },
//!                             "appearance": [f32; APPEARANCE_DIM] } } }
//! ```
//! Attribute names (all values are strings):
//! - every type: `size` ∈ small / medium / large (tercile of footprint area among all generated
//!   objects of the same type);
//! - Car: `colour` ∈ white black silver grey red blue green yellow, `body` ∈ sedan hatchback van
//!   SUV truck;
//! - Building: `colour` ∈ brick-red white grey beige brown dark, `roof` ∈ flat pitched,
//!   `shape` ∈ rectangular L-shaped;
//! - Parking: `surface` ∈ asphalt gravel paved grass, `cover` ∈ open covered;
//! - Ground: `surface` ∈ grass paved gravel, `kind` ∈ lawn square field pitch.
//!
//! `appearance` = normalise(Σ_attr d(name=value) + d(type=T) + ε), where each `d(·)` is a
//! fixed pseudo-random unit vector drawn from the seed (stream `appearance-dir/name=value`),
//! and ε is Gaussian noise with total norm ≈ 0.35 of the signal's norm (stream
//! `appearance/{map}/{id}`). Values are L2-normalised and then written as f32.

use std::collections::BTreeMap;

use crate::model::ObjectType;
use crate::rng::Rng;

/// The length of an appearance vector (re-exported as `synth::APPEARANCE_DIM`).
pub const APPEARANCE_DIM: usize = 32;

pub type Attrs = BTreeMap<&'static str, &'static str>;

pub const CAR_COLOURS: [(&str, f64); 8] = [
    ("white", 0.24),
    ("black", 0.17),
    ("silver", 0.17),
    ("grey", 0.15),
    ("red", 0.09),
    ("blue", 0.10),
    ("green", 0.04),
    ("yellow", 0.04),
];
pub const BUILDING_COLOURS: [(&str, f64); 6] = [
    ("brick-red", 0.28),
    ("white", 0.16),
    ("grey", 0.2),
    ("beige", 0.16),
    ("brown", 0.12),
    ("dark", 0.08),
];

/// Relative noise norm of the appearance vector.
pub const NOISE_RATIO: f64 = 0.35;

pub fn weighted(items: &[(&'static str, f64)], rng: &mut Rng) -> &'static str {
    let total: f64 = items.iter().map(|x| x.1).sum();
    let mut u = rng.f64() * total;
    for &(v, w) in items {
        if u < w {
            return v;
        }
        u -= w;
    }
    items.last().map_or("", |x| x.0)
}

pub fn car_colour(rng: &mut Rng) -> &'static str {
    weighted(&CAR_COLOURS, rng)
}

pub fn building_colour(rng: &mut Rng) -> &'static str {
    weighted(&BUILDING_COLOURS, rng)
}

pub fn roof(height: f64, rng: &mut Rng) -> &'static str {
    let p_flat = if height > 15.0 { 0.8 } else { 0.4 };
    if rng.bernoulli(p_flat) {
        "flat"
    } else {
        "pitched"
    }
}

/// Body type from the (real) car length.
pub fn car_body(len: f64, rng: &mut Rng) -> &'static str {
    if len > 6.3 {
        weighted(&[("van", 0.5), ("truck", 0.5)], rng)
    } else if len > 5.0 {
        weighted(&[("SUV", 0.45), ("van", 0.3), ("sedan", 0.25)], rng)
    } else {
        weighted(&[("sedan", 0.5), ("hatchback", 0.4), ("SUV", 0.1)], rng)
    }
}

pub fn parking_surface(rng: &mut Rng) -> &'static str {
    weighted(
        &[
            ("asphalt", 0.7),
            ("gravel", 0.15),
            ("paved", 0.1),
            ("grass", 0.05),
        ],
        rng,
    )
}

pub fn parking_cover(rng: &mut Rng) -> &'static str {
    if rng.bernoulli(0.12) {
        "covered"
    } else {
        "open"
    }
}

pub fn ground_kind(rng: &mut Rng) -> &'static str {
    weighted(
        &[
            ("lawn", 0.4),
            ("square", 0.2),
            ("field", 0.25),
            ("pitch", 0.15),
        ],
        rng,
    )
}

pub fn ground_surface(kind: &str, rng: &mut Rng) -> &'static str {
    if kind == "square" {
        if rng.bernoulli(0.75) {
            "paved"
        } else {
            "gravel"
        }
    } else {
        "grass"
    }
}

/// Tercile thresholds of a metric (e.g. footprint area) over all objects of one type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Terciles {
    pub t1: f64,
    pub t2: f64,
}

impl Terciles {
    pub fn from_values(mut v: Vec<f64>) -> Terciles {
        if v.is_empty() {
            return Terciles { t1: 0.0, t2: 0.0 };
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        Terciles {
            t1: v[n / 3],
            t2: v[(2 * n) / 3],
        }
    }

    pub fn class(&self, x: f64) -> &'static str {
        if x < self.t1 {
            "small"
        } else if x < self.t2 {
            "medium"
        } else {
            "large"
        }
    }
}

fn unit_direction(seed: u64, key: &str) -> [f64; APPEARANCE_DIM] {
    let mut rng = Rng::derive(seed, &format!("appearance-dir/{key}"));
    let mut d = [0.0; APPEARANCE_DIM];
    loop {
        for x in d.iter_mut() {
            *x = rng.normal();
        }
        let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n > 1e-9 {
            d.iter_mut().for_each(|x| *x /= n);
            return d;
        }
    }
}

/// The fixed directions of every attribute value, computed once per seed.
#[derive(Debug, Clone)]
pub struct Directions {
    seed: u64,
    cache: BTreeMap<String, [f64; APPEARANCE_DIM]>,
}

impl Directions {
    pub fn new(seed: u64) -> Directions {
        Directions {
            seed,
            cache: BTreeMap::new(),
        }
    }

    fn get(&mut self, key: String) -> [f64; APPEARANCE_DIM] {
        let seed = self.seed;
        *self
            .cache
            .entry(key)
            .or_insert_with_key(|k| unit_direction(seed, k))
    }

    /// The direction of one key: `type=Car`, `colour=red`, ... (a world constant of the seed).
    pub fn direction(&mut self, key: &str) -> [f64; APPEARANCE_DIM] {
        self.get(key.to_string())
    }

    /// The appearance vector of one object (`rng` is that object's own stream).
    pub fn appearance(&mut self, kind: ObjectType, attrs: &Attrs, rng: &mut Rng) -> Vec<f32> {
        let mut s = self.get(format!("type={}", kind.as_str()));
        for (k, v) in attrs {
            let d = self.get(format!("{k}={v}"));
            s.iter_mut().zip(d).for_each(|(a, b)| *a += b);
        }
        let norm = s.iter().map(|x| x * x).sum::<f64>().sqrt();
        let sigma = NOISE_RATIO * norm / (APPEARANCE_DIM as f64).sqrt();
        s.iter_mut().for_each(|x| *x += sigma * rng.normal());
        let n = s.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
        s.iter().map(|x| (x / n) as f32).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cos(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum()
    }

    #[test]
    fn appearance_is_unit_and_encodes_attributes() {
        let mut d = Directions::new(0);
        let a: Attrs = [("colour", "white"), ("size", "small"), ("body", "sedan")]
            .into_iter()
            .collect();
        let b: Attrs = [("colour", "red"), ("size", "large"), ("body", "van")]
            .into_iter()
            .collect();
        let mut rng = Rng::new(9);
        let (mut same, mut diff) = (0.0, 0.0);
        for _ in 0..50 {
            let x = d.appearance(ObjectType::Car, &a, &mut rng);
            let y = d.appearance(ObjectType::Car, &a, &mut rng);
            let z = d.appearance(ObjectType::Car, &b, &mut rng);
            assert_eq!(x.len(), APPEARANCE_DIM);
            assert!((cos(&x, &x) - 1.0).abs() < 1e-5);
            same += cos(&x, &y);
            diff += cos(&x, &z);
        }
        assert!(same / 50.0 > 0.8, "{}", same / 50.0);
        assert!(diff / 50.0 < 0.5, "{}", diff / 50.0);
    }

    #[test]
    fn terciles_split_in_thirds() {
        let t = Terciles::from_values((0..90).map(f64::from).collect());
        assert_eq!(t.class(0.0), "small");
        assert_eq!(t.class(45.0), "medium");
        assert_eq!(t.class(89.0), "large");
    }
}
