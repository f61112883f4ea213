//! Descriptions of objects: varied templates naming the category (or an alias), one or two
//! attributes and a spatial relation to a named landmark or a neighbouring object; about 10%
//! name no category at all (the caller decides which).

use crate::model::ObjectType;
use crate::rng::Rng;

use super::layout::{LObj, MapLayout};
use super::phrases::*;
use crate::geometry::P2;

pub use super::phrases::{CATEGORY_WORDS, mentions_category};

/// One generated description and its parse (`processed_descriptions.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct Desc {
    pub text: String,
    pub target: String,
    pub landmarks: Vec<String>,
    pub surroundings: Vec<String>,
    /// The object the relation refers to, if any (a waypoint candidate).
    pub reference: Option<usize>,
}

/// Per-map context: nearest neighbours and named landmarks.
pub struct MapText<'a> {
    pub layout: &'a MapLayout,
    neighbours: Vec<Vec<(usize, f64)>>,
    named: Vec<usize>,
}

enum Rel {
    Ref {
        phrase: String,
        reference: usize,
        landmark: String,
    },
    Plain {
        phrase: String,
        surroundings: Vec<String>,
    },
}

impl<'a> MapText<'a> {
    pub fn new(layout: &'a MapLayout) -> MapText<'a> {
        let objs = &layout.objects;
        let centres: Vec<P2> = objs.iter().map(LObj::centre).collect();
        let neighbours = (0..objs.len())
            .map(|i| {
                let mut v: Vec<(usize, f64)> = (0..objs.len())
                    .filter(|&j| {
                        j != i && objs[i].container != Some(j) && objs[j].container != Some(i)
                    })
                    .map(|j| (j, dist(centres[i], centres[j])))
                    .filter(|x| x.1 < 80.0)
                    .collect();
                v.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
                v.truncate(8);
                v
            })
            .collect();
        let named = (0..objs.len())
            .filter(|&i| !objs[i].name.is_empty())
            .collect();
        MapText {
            layout,
            neighbours,
            named,
        }
    }

    fn obj(&self, i: usize) -> &LObj {
        &self.layout.objects[i]
    }

    fn nearest_named(&self, i: usize, max_d: f64) -> Option<(usize, f64)> {
        let c = self.obj(i).centre();
        self.named
            .iter()
            .filter(|&&j| j != i)
            .map(|&j| (j, dist(c, self.obj(j).centre())))
            .filter(|x| x.1 <= max_d)
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
    }

    fn near_word(&self, d: f64, from: P2, to: P2, rng: &mut Rng) -> String {
        let dir = format!("{} of", compass(from, to));
        let opts: Vec<String> = if d < 45.0 {
            vec![
                "next to".into(),
                "beside".into(),
                "near".into(),
                "close to".into(),
                dir,
            ]
        } else if d < 100.0 {
            vec![
                "near".into(),
                "across from".into(),
                "not far from".into(),
                dir,
            ]
        } else {
            vec![dir.clone(), dir]
        };
        rng.pick(&opts).cloned().unwrap_or_default()
    }

    fn ref_rel(&self, i: usize, j: usize, d: f64, rng: &mut Rng) -> Rel {
        let (from, to) = (self.obj(j).centre(), self.obj(i).centre());
        let p = short_phrase(self.obj(j), rng);
        let w = self.near_word(d, from, to, rng);
        Rel::Ref {
            phrase: format!("{w} {}", with_the(&p)),
            reference: j,
            landmark: p.0,
        }
    }

    fn area_phrase(&self, i: usize) -> String {
        let b = self.layout.meta.bounds;
        let mid = [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
        let c = self.obj(i).centre();
        let r = 0.15 * (b[2] - b[0]).min(b[3] - b[1]);
        if dist(mid, c) < r {
            "near the middle of the map".to_string()
        } else {
            format!("in the {} part of the map", compass(mid, c))
        }
    }

    fn area_rel(&self, i: usize) -> Rel {
        Rel::Plain {
            phrase: self.area_phrase(i),
            surroundings: Vec::new(),
        }
    }

    fn relation(&self, i: usize, rng: &mut Rng) -> Rel {
        let o = self.obj(i);
        let mut opts: Vec<(f64, u8)> = vec![(0.3, 0)];
        let row = o
            .row
            .and_then(|(r, k)| self.layout.rows.get(r).map(|row| (row, k)));
        if let Some((row, k)) = row
            && row.len() >= 3
        {
            opts.push(if k == 0 || k + 1 == row.len() {
                (2.0, 1)
            } else {
                (1.5, 2)
            });
        }
        if o.container.is_some() {
            opts.push((1.5, 3));
        }
        let landmark = self.nearest_named(i, 200.0);
        if landmark.is_some() {
            opts.push((2.0, 4));
        }
        let nb = self.neighbours[i].first().copied().filter(|x| x.1 < 60.0);
        if nb.is_some() {
            opts.push((2.0, 5));
        }
        let between = self.opposite_pair(i);
        if o.kind != ObjectType::Car && between.is_some() {
            opts.push((0.8, 6));
        }
        let w: Vec<f64> = opts.iter().map(|x| x.0).collect();
        let choice = opts[weighted_index(rng, &w)].1;
        match (choice, row, landmark, nb, between) {
            (1, Some((row, _)), ..) => {
                let phrase = if rng.bernoulli(0.5) {
                    "at the end of the row of parked cars".to_string()
                } else {
                    format!("at the end of a row of {} cars", row.len())
                };
                Rel::Plain {
                    phrase,
                    surroundings: vec!["row of cars".into()],
                }
            }
            (2, Some((row, k)), ..) => self.between(i, row[k - 1], row[k + 1], rng),
            (3, ..) => match o.container {
                Some(lot) => {
                    let lo = self.obj(lot);
                    let noun = pick(rng, &["parking lot", "car park"]);
                    let phrase = if rng.bernoulli(0.4) {
                        format!(
                            "on the {} side of the {} {noun}",
                            compass(lo.centre(), o.centre()),
                            attr(lo, "surface")
                        )
                    } else {
                        format!("in the {} {noun}", attr(lo, "surface"))
                    };
                    Rel::Ref {
                        phrase,
                        reference: lot,
                        landmark: noun.to_string(),
                    }
                }
                None => self.area_rel(i),
            },
            (4, _, Some((j, d)), ..) => self.ref_rel(i, j, d, rng),
            (5, _, _, Some((j, d)), _) => self.ref_rel(i, j, d, rng),
            (6, .., Some((a, b))) => self.between(i, a, b, rng),
            _ => self.area_rel(i),
        }
    }

    /// Two close neighbours on roughly opposite sides of `i`.
    fn opposite_pair(&self, i: usize) -> Option<(usize, usize)> {
        let c = self.obj(i).centre();
        let nb = &self.neighbours[i];
        for (x, &(a, da)) in nb.iter().enumerate().take(4) {
            for &(b, db) in nb.iter().skip(x + 1).take(4) {
                if da > 50.0 || db > 50.0 {
                    continue;
                }
                let (pa, pb) = (self.obj(a).centre(), self.obj(b).centre());
                let va = [pa[0] - c[0], pa[1] - c[1]];
                let vb = [pb[0] - c[0], pb[1] - c[1]];
                let cos = (va[0] * vb[0] + va[1] * vb[1]) / (da * db).max(1e-9);
                if cos < -0.5 {
                    return Some((a, b));
                }
            }
        }
        None
    }

    fn between(&self, _i: usize, a: usize, b: usize, rng: &mut Rng) -> Rel {
        let pa = short_phrase(self.obj(a), rng);
        let pb = short_phrase(self.obj(b), rng);
        Rel::Ref {
            phrase: format!("between {} and {}", with_the(&pa), with_the(&pb)),
            reference: a,
            landmark: pa.0,
        }
    }

    /// A description of object `i`; `no_category` asks for one that names no category word.
    pub fn describe(&self, i: usize, no_category: bool, rng: &mut Rng) -> Desc {
        if no_category {
            return self.describe_plain(i, rng);
        }
        let o = self.obj(i);
        let p = target_phrase(o, rng);
        let rel = self.relation(i, rng);
        let (r, reference, mut landmarks, mut surroundings) = match rel {
            Rel::Ref {
                phrase,
                reference,
                landmark,
            } => (phrase, Some(reference), vec![landmark], Vec::new()),
            Rel::Plain {
                phrase,
                surroundings,
            } => (phrase, None, Vec::new(), surroundings),
        };
        let a = article(&p);
        let mut text = match rng.below(10) {
            0 => format!("The {p} {r}."),
            1 => format!("{}, there is {a} {p}.", capitalise(&r)),
            2 => format!("Find the {p} {r}."),
            3 => format!("Look for {a} {p} that is {r}."),
            4 => format!("Fly to the {p} located {r}."),
            5 => format!("The target is {a} {p} {r}."),
            6 => format!("Go to the {p}. It is {r}."),
            7 => format!("Please inspect the {p} {r}."),
            8 => format!("There is {a} {p} {r}. That is the target."),
            _ => format!("{} {p} {r}.", capitalise(a)),
        };
        if !o.name.is_empty() && rng.bernoulli(0.5) {
            text = format!("{} is the {p} {r}.", o.name);
            landmarks.insert(0, o.name.clone());
        }
        if o.kind == ObjectType::Car
            && o.container.is_none()
            && o.row.is_some()
            && rng.bernoulli(0.3)
        {
            text = format!("{} It is parked along the street.", text);
            surroundings.push("street".into());
        }
        Desc {
            text,
            target: p,
            landmarks,
            surroundings,
            reference,
        }
    }

    fn describe_plain(&self, i: usize, rng: &mut Rng) -> Desc {
        let o = self.obj(i);
        let adjs = plain_adjectives(o, rng);
        let rel = match self.nearest_named(i, 300.0) {
            Some((j, d)) if rng.bernoulli(0.8) => self.ref_rel(i, j, d, rng),
            _ => self.area_rel(i),
        };
        let (r, reference, landmarks) = match rel {
            Rel::Ref {
                phrase,
                reference,
                landmark,
            } => (phrase, Some(reference), vec![landmark]),
            Rel::Plain { phrase, .. } => (phrase, None, Vec::new()),
        };
        let adj_list = adjs.join(" ");
        let adj_and = adjs.join(" and ");
        let noun = pick(rng, &["one", "object", "thing"]);
        let text = match rng.below(5) {
            0 => format!("The target is {adj_and} and sits {r}."),
            1 => format!("Look for the {adj_list} {noun} {r}."),
            2 => format!("It is {adj_and}, {r}."),
            3 => format!("Find the {adj_list} {noun} {r}."),
            _ => format!("{}, look for something {adj_and}.", capitalise(&r)),
        };
        let text = if mentions_category(&text) {
            // A neighbour phrase slipped in: fall back to the map-relative relation.
            format!("The target is {adj_and} and lies {}.", self.area_phrase(i))
        } else {
            text
        };
        let landmarks = if reference.is_some() && !mentions_category(&landmarks.join(" ")) {
            landmarks
        } else {
            Vec::new()
        };
        Desc {
            text,
            target: noun.to_string(),
            landmarks,
            surroundings: Vec::new(),
            reference,
        }
    }
}

/// A slightly different copy of a description, as in the ~1% of real CityNav records whose
/// `descriptions[0]` differs from the CityRefer text.
pub fn variant(text: &str, rng: &mut Rng) -> String {
    match rng.below(3) {
        0 => text.to_lowercase(),
        1 => format!("{} please.", text.trim_end_matches('.')),
        _ => text.replacen(' ', "  ", 1),
    }
}
