//! Real CityRefer object box sizes (`data/cityrefer_bbox_size.csv`, SensatUrban label ids
//! 0 Ground, 2 Building, 5 Parking, 9 Car), compiled in and sampled per object type.
//!
//! Rows are filtered to plausible footprints for the role they play (e.g. a car row must look
//! like one car: 3–8.5 m long); the generator never rescales a car, only the lots around them.

use std::sync::OnceLock;

use crate::model::ObjectType;
use crate::rng::Rng;

const BBOX_CSV: &str = include_str!("../../data/cityrefer_bbox_size.csv");

/// One box: `len` ≥ `wid` (the longer horizontal side first), `height`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxSize {
    pub len: f64,
    pub wid: f64,
    pub height: f64,
}

#[derive(Debug, Default)]
pub struct SizeTable {
    pub ground: Vec<BoxSize>,
    pub building: Vec<BoxSize>,
    pub parking: Vec<BoxSize>,
    pub car: Vec<BoxSize>,
}

fn plausible(kind: ObjectType, b: &BoxSize) -> bool {
    match kind {
        ObjectType::Car => {
            (3.0..=8.5).contains(&b.len) && b.wid >= 1.4 && (0.8..=4.5).contains(&b.height)
        }
        ObjectType::Building => b.wid >= 4.0 && b.len <= 120.0 && b.height >= 2.5,
        ObjectType::Parking => b.wid >= 1.8 && b.len <= 240.0,
        ObjectType::Ground => b.wid >= 4.0 && b.len <= 380.0,
    }
}

fn parse() -> SizeTable {
    let mut t = SizeTable::default();
    for line in BBOX_CSV.lines().skip(1) {
        let f: Vec<&str> = line.trim().split(',').collect();
        if f.len() != 5 {
            continue;
        }
        let num = |s: &str| {
            s.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
        };
        let (Some(x), Some(y), Some(z)) = (num(f[1]), num(f[2]), num(f[3])) else {
            continue;
        };
        let b = BoxSize {
            len: x.max(y),
            wid: x.min(y),
            height: z,
        };
        let kind = match f[4].trim() {
            "0" => ObjectType::Ground,
            "2" => ObjectType::Building,
            "5" => ObjectType::Parking,
            "9" => ObjectType::Car,
            _ => continue,
        };
        if plausible(kind, &b) {
            t.rows_mut(kind).push(b);
        }
    }
    t
}

impl SizeTable {
    fn rows_mut(&mut self, kind: ObjectType) -> &mut Vec<BoxSize> {
        match kind {
            ObjectType::Ground => &mut self.ground,
            ObjectType::Building => &mut self.building,
            ObjectType::Parking => &mut self.parking,
            ObjectType::Car => &mut self.car,
        }
    }

    pub fn rows(&self, kind: ObjectType) -> &[BoxSize] {
        match kind {
            ObjectType::Ground => &self.ground,
            ObjectType::Building => &self.building,
            ObjectType::Parking => &self.parking,
            ObjectType::Car => &self.car,
        }
    }

    /// A uniformly drawn row of `kind` whose longer side is at most `max_len` (up to 48 draws;
    /// then the smallest row seen, so the caller always gets a real size).
    pub fn sample(&self, kind: ObjectType, max_len: f64, rng: &mut Rng) -> Option<BoxSize> {
        let rows = self.rows(kind);
        let mut smallest: Option<BoxSize> = None;
        for _ in 0..48 {
            let b = *rng.pick(rows)?;
            if b.len <= max_len {
                return Some(b);
            }
            if smallest.is_none_or(|s| b.len < s.len) {
                smallest = Some(b);
            }
        }
        smallest.filter(|s| s.len <= max_len)
    }

    /// Of `tries` draws (each within `max_len`), the row closest in footprint to `like`.
    pub fn sample_like(
        &self,
        kind: ObjectType,
        like: BoxSize,
        max_len: f64,
        tries: usize,
        rng: &mut Rng,
    ) -> Option<BoxSize> {
        let score = |b: &BoxSize| {
            (b.len - like.len).abs()
                + (b.wid - like.wid).abs()
                + 0.5 * (b.height - like.height).abs()
        };
        let mut best: Option<BoxSize> = None;
        for _ in 0..tries {
            if let Some(b) = self.sample(kind, max_len, rng)
                && best.is_none_or(|x| score(&b) < score(&x))
            {
                best = Some(b);
            }
        }
        best
    }
}

/// The parsed, filtered table (parsed once).
pub fn table() -> &'static SizeTable {
    static T: OnceLock<SizeTable> = OnceLock::new();
    T.get_or_init(parse)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn real_rows_per_type() {
        let t = table();
        // 1934 car rows, of which the car-like ones remain; all four types present.
        assert!(t.car.len() > 1500, "{}", t.car.len());
        assert!(t.building.len() > 1200, "{}", t.building.len());
        assert!(t.parking.len() > 100, "{}", t.parking.len());
        assert!(t.ground.len() > 200, "{}", t.ground.len());
        assert!(t.car.iter().all(|b| b.len >= b.wid && b.len <= 8.5));
        let mut rng = Rng::new(1);
        let b = t.sample(ObjectType::Building, 20.0, &mut rng);
        assert!(b.is_some_and(|b| b.len <= 20.0));
    }
}
