//! Placing the objects of one map: a rotated street grid (kept free of buildings, lots and
//! grounds), ground regions, parking lots filled with rows of cars, clusters of similar
//! buildings, and rows of cars parked along the streets.
//!
//! No two footprints overlap, except cars inside their own parking lot. Every size is a real
//! CityRefer box size ([`super::sizes`]); lots are enlarged where needed to hold one row of
//! cars. Object counts depend on the map's area only, never on `--scale`.

use std::f64::consts::{FRAC_PI_2, PI};

use crate::model::{MapMeta, ObjectType};
use crate::rng::Rng;

use super::appearance::{self as ap, Attrs};
use super::names::landmark_name;
use super::sizes::{self, SizeTable};
use crate::geometry::{self as geom, Aabb, Grid, P2};

/// One placed object. Its index in [`MapLayout::objects`] is its CityRefer object id.
#[derive(Debug, Clone)]
pub struct LObj {
    pub kind: ObjectType,
    /// Footprint, CCW open ring, rounded to millimetres.
    pub poly: Vec<P2>,
    pub aabb: Aabb,
    pub height: f64,
    /// Landmark name, "" if none.
    pub name: String,
    /// Attributes without `size` (added once the per-type terciles are known).
    pub attrs: Attrs,
    /// Footprint area, m².
    pub area: f64,
    /// The parking lot a car stands in.
    pub container: Option<usize>,
    /// (row index in [`MapLayout::rows`], position in the row) for cars parked in a row.
    pub row: Option<(usize, usize)>,
}

impl LObj {
    pub fn centre(&self) -> P2 {
        [
            (self.aabb[0] + self.aabb[2]) / 2.0,
            (self.aabb[1] + self.aabb[3]) / 2.0,
        ]
    }
}

/// All objects of one map, by id.
#[derive(Debug, Clone)]
pub struct MapLayout {
    pub map: String,
    pub area_name: String,
    pub block: String,
    pub meta: MapMeta,
    pub objects: Vec<LObj>,
    /// Rows of parked cars, object ids in order along the row.
    pub rows: Vec<Vec<usize>>,
}

impl MapLayout {
    pub fn count(&self, kind: ObjectType) -> usize {
        self.objects.iter().filter(|o| o.kind == kind).count()
    }
}

pub(super) struct Street {
    pub(super) poly: Vec<P2>,
    pub(super) aabb: Aabb,
    pub(super) a: P2,
    pub(super) u: P2,
    pub(super) n: P2,
    pub(super) len: f64,
    pub(super) width: f64,
    pub(super) angle: f64,
}

pub(super) struct Builder {
    pub(super) bounds: Aabb,
    pub(super) area_name: String,
    pub(super) rng: Rng,
    pub(super) sizes: &'static SizeTable,
    pub(super) objs: Vec<LObj>,
    pub(super) grid: Grid,
    pub(super) streets: Vec<Street>,
    pub(super) rows: Vec<Vec<usize>>,
    pub(super) scratch: Vec<u32>,
    pub(super) angle: f64,
    pub(super) names: Vec<String>,
}

fn min_gap(a: ObjectType, b: ObjectType) -> f64 {
    use ObjectType::*;
    match (a, b) {
        (Car, Car) => 0.3,
        (Building, Building) => 1.5,
        (Car, _) | (_, Car) => 0.5,
        _ => 1.0,
    }
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// Target counts for a map of `w` × `h` metres (a 400 m × 400 m map is the reference).
fn targets(w: f64, h: f64, rng: &mut Rng) -> [usize; 4] {
    let a = w * h / 160_000.0;
    let n = |lo: f64, hi: f64, min: usize, rng: &mut Rng| {
        ((a * rng.range(lo, hi)).round() as usize).max(min)
    };
    let buildings = n(45.0, 88.0, 3, rng);
    let cars = n(140.0, 290.0, 8, rng);
    let lots = n(6.5, 14.5, 1, rng);
    let grounds = n(4.5, 11.5, 1, rng);
    [buildings, cars, lots, grounds]
}

impl Builder {
    pub(super) fn w(&self) -> f64 {
        self.bounds[2] - self.bounds[0]
    }

    pub(super) fn h(&self) -> f64 {
        self.bounds[3] - self.bounds[1]
    }

    pub(super) fn random_point(&mut self, margin: f64) -> P2 {
        let b = self.bounds;
        let mx = margin.min(self.w() / 2.0 - 0.5).max(0.0);
        let my = margin.min(self.h() / 2.0 - 0.5).max(0.0);
        [
            self.rng.range(b[0] + mx, b[2] - mx),
            self.rng.range(b[1] + my, b[3] - my),
        ]
    }

    pub(super) fn fits(
        &mut self,
        poly: &[P2],
        kind: ObjectType,
        container: Option<usize>,
        respect_streets: bool,
    ) -> bool {
        if !geom::within_bounds(poly, &self.bounds, 0.5) {
            return false;
        }
        let bb = geom::aabb(poly);
        if kind != ObjectType::Car && respect_streets {
            for st in &self.streets {
                if geom::aabb_gap(&bb, &st.aabb) < 0.5
                    && geom::polygon_clearance(poly, &st.poly) < 0.5
                {
                    return false;
                }
            }
        }
        let q = [bb[0] - 2.0, bb[1] - 2.0, bb[2] + 2.0, bb[3] + 2.0];
        let mut cand = std::mem::take(&mut self.scratch);
        self.grid.query(&q, &mut cand);
        let ok = cand.iter().all(|&id| {
            let id = id as usize;
            if Some(id) == container {
                return true;
            }
            let o = &self.objs[id];
            let gap = min_gap(kind, o.kind);
            geom::aabb_gap(&bb, &o.aabb) >= gap || geom::polygon_clearance(poly, &o.poly) >= gap
        });
        self.scratch = cand;
        ok
    }

    pub(super) fn add(
        &mut self,
        kind: ObjectType,
        poly: Vec<P2>,
        height: f64,
        attrs: Attrs,
    ) -> usize {
        let aabb = geom::aabb(&poly);
        let id = self.objs.len();
        self.grid.insert(id as u32, &aabb);
        let area = geom::shoelace(&poly);
        self.objs.push(LObj {
            kind,
            poly,
            aabb,
            height,
            name: String::new(),
            attrs,
            area,
            container: None,
            row: None,
        });
        id
    }

    pub(super) fn grid_angle(&mut self) -> f64 {
        if self.rng.bernoulli(0.5) {
            self.angle
        } else {
            self.angle + FRAC_PI_2
        }
    }

    fn build_streets(&mut self) {
        let b = self.bounds;
        let corners = [[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]];
        for dir in [self.angle, self.angle + FRAC_PI_2] {
            let u = [dir.cos(), dir.sin()];
            let n = [-u[1], u[0]];
            let proj: Vec<f64> = corners.iter().map(|c| c[0] * n[0] + c[1] * n[1]).collect();
            let lo = proj.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = proj.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let mut offsets = Vec::new();
            let mut d = lo + self.rng.range(30.0, 75.0);
            while d < hi - 25.0 {
                offsets.push(d);
                d += self.rng.range(75.0, 130.0);
            }
            if offsets.is_empty() {
                offsets.push((lo + hi) / 2.0 + self.rng.range(-0.1, 0.1) * (hi - lo));
            }
            for d in offsets {
                let Some((p, q)) = geom::clip_line([n[0] * d, n[1] * d], u, &b) else {
                    continue;
                };
                let len = (q[0] - p[0]).hypot(q[1] - p[1]);
                if len < 20.0 {
                    continue;
                }
                let width = self.rng.range(12.0, 16.0);
                let mid = [(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0];
                let poly = geom::rect(mid, len + 2.0, width, dir);
                let aabb = geom::aabb(&poly);
                self.streets.push(Street {
                    poly,
                    aabb,
                    a: p,
                    u,
                    n,
                    len,
                    width,
                    angle: dir,
                });
            }
        }
    }

    fn place_ground(&mut self, respect_streets: bool, max_frac: f64) -> bool {
        let limit = max_frac * self.w().min(self.h());
        for _ in 0..40 {
            let Some(sz) = self.sizes.sample(ObjectType::Ground, limit, &mut self.rng) else {
                return false;
            };
            let (rx, ry) = (sz.len / 2.0, sz.wid / 2.0);
            let c = self.random_point(rx + 1.0);
            let k = 6 + self.rng.below(5);
            let ang = self.rng.range(0.0, PI);
            let poly = geom::star_polygon(c, rx, ry, ang, k, &mut self.rng);
            if self.fits(&poly, ObjectType::Ground, None, respect_streets) {
                let kind = ap::ground_kind(&mut self.rng);
                let surface = ap::ground_surface(kind, &mut self.rng);
                let attrs: Attrs = [("kind", kind), ("surface", surface)].into_iter().collect();
                self.add(ObjectType::Ground, poly, sz.height, attrs);
                return true;
            }
        }
        false
    }

    /// One cluster of similar buildings along a street-aligned axis; returns how many were placed.
    fn place_cluster(&mut self, max_n: usize, respect_streets: bool) -> usize {
        let limit = 0.3 * self.w().min(self.h());
        let Some(template) = self
            .sizes
            .sample(ObjectType::Building, limit, &mut self.rng)
        else {
            return 0;
        };
        let m = (1 + self.rng.below(7)).min(max_n);
        let alpha = if self.rng.bernoulli(0.8) {
            self.grid_angle() + self.rng.normal() * 0.05
        } else {
            self.rng.range(0.0, PI)
        };
        let long_along = self.rng.bernoulli(0.5);
        let (u, v) = ([alpha.cos(), alpha.sin()], [-alpha.sin(), alpha.cos()]);
        let origin = self.random_point(10.0);
        let colour = ap::building_colour(&mut self.rng);
        let roof = ap::roof(template.height, &mut self.rng);
        let l_cluster = self.rng.bernoulli(0.3);
        let mut cursor = 0.0;
        let mut placed = 0;
        for _ in 0..m {
            let Some(b) =
                self.sizes
                    .sample_like(ObjectType::Building, template, limit, 6, &mut self.rng)
            else {
                break;
            };
            let along = if long_along { b.len } else { b.wid };
            let ang = if long_along { alpha } else { alpha + FRAC_PI_2 };
            let lat = self.rng.normal();
            let t = cursor + along / 2.0;
            let centre = [
                origin[0] + u[0] * t + v[0] * lat,
                origin[1] + u[1] * t + v[1] * lat,
            ];
            let l_shaped = b.wid >= 10.0 && self.rng.bernoulli(if l_cluster { 0.8 } else { 0.05 });
            let poly = if l_shaped {
                let (nl, nw) = (
                    b.len * self.rng.range(0.35, 0.6),
                    b.wid * self.rng.range(0.35, 0.6),
                );
                let corner = self.rng.below(4);
                geom::l_shape(centre, b.len, b.wid, ang, nl, nw, corner)
            } else {
                geom::rect(centre, b.len, b.wid, ang)
            };
            cursor += along + self.rng.range(2.0, 7.0);
            if !self.fits(&poly, ObjectType::Building, None, respect_streets) {
                continue;
            }
            let colour = if self.rng.bernoulli(0.85) {
                colour
            } else {
                ap::building_colour(&mut self.rng)
            };
            let roof = if self.rng.bernoulli(0.85) {
                roof
            } else {
                ap::roof(b.height, &mut self.rng)
            };
            let shape = if l_shaped { "L-shaped" } else { "rectangular" };
            let attrs: Attrs = [("colour", colour), ("roof", roof), ("shape", shape)]
                .into_iter()
                .collect();
            let id = self.add(ObjectType::Building, poly, b.height, attrs);
            if self.rng.bernoulli(0.25) {
                self.name_building(id);
            }
            placed += 1;
        }
        placed
    }

    fn name_building(&mut self, id: usize) {
        for _ in 0..12 {
            let name = landmark_name(&self.area_name, &mut self.rng);
            if !self.names.contains(&name) {
                self.names.push(name.clone());
                self.objs[id].name = name;
                return;
            }
        }
    }

    fn count(&self, kind: ObjectType) -> usize {
        self.objs.iter().filter(|o| o.kind == kind).count()
    }
}

/// Lays out one map. Deterministic in (`seed`, `map`).
pub fn build(seed: u64, map: &str, meta: &MapMeta) -> MapLayout {
    let (area_name, block) = map.split_once("_block_").unwrap_or((map, "0"));
    let bounds = meta.bounds;
    let mut rng = Rng::derive(seed, &format!("layout/{map}"));
    let angle = if rng.bernoulli(0.3) {
        0.0
    } else {
        rng.range(-0.6, 0.6)
    };
    let mut b = Builder {
        bounds,
        area_name: area_name.to_string(),
        rng,
        sizes: sizes::table(),
        objs: Vec::new(),
        grid: Grid::new(&bounds, 16.0),
        streets: Vec::new(),
        rows: Vec::new(),
        scratch: Vec::new(),
        angle,
        names: Vec::new(),
    };
    let [n_build, n_car, n_lot, n_ground] = targets(b.w(), b.h(), &mut b.rng);
    b.build_streets();
    for _ in 0..n_ground {
        b.place_ground(true, 0.5);
    }
    for _ in 0..n_lot {
        b.place_lot(true, 0.45);
    }
    let mut placed = 0;
    let mut tries = 0;
    while placed < n_build && tries < 10 * n_build + 40 {
        placed += b.place_cluster(n_build - placed, true);
        tries += 1;
    }
    let lot_cars = b.count(ObjectType::Car);
    let street_target = n_car.saturating_sub(lot_cars).max(n_car * 35 / 100);
    let (mut placed, mut tries) = (0, 0);
    while placed < street_target && tries < 400 {
        placed += b.place_street_row(street_target - placed);
        tries += 1;
    }
    // Every map holds every type: retry small, then ignoring the street corridors.
    for respect in [true, false] {
        if b.count(ObjectType::Ground) == 0 {
            b.place_ground(respect, 0.25);
        }
        if b.count(ObjectType::Parking) == 0 {
            b.place_lot(respect, 0.3);
        }
        if b.count(ObjectType::Building) == 0 {
            for _ in 0..20 {
                if b.place_cluster(2, respect) > 0 {
                    break;
                }
            }
        }
    }
    if b.count(ObjectType::Car) == 0 {
        b.place_lone_car();
    }
    finish(b, map, block, meta)
}

/// Shuffles ids (CityRefer ids carry no spatial order) and rounds the geometry.
fn finish(mut b: Builder, map: &str, block: &str, meta: &MapMeta) -> MapLayout {
    let n = b.objs.len();
    let mut perm: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = b.rng.below(i + 1);
        perm.swap(i, j);
    }
    // perm[new] = old; inverse maps old → new.
    let mut inv = vec![0; n];
    for (new, &old) in perm.iter().enumerate() {
        inv[old] = new;
    }
    let mut objects: Vec<LObj> = perm.iter().map(|&old| b.objs[old].clone()).collect();
    for o in &mut objects {
        o.container = o.container.map(|c| inv[c]);
        for p in &mut o.poly {
            *p = [round3(p[0]), round3(p[1])];
        }
        o.aabb = geom::aabb(&o.poly);
        o.area = geom::shoelace(&o.poly);
    }
    let rows = std::mem::take(&mut b.rows)
        .into_iter()
        .map(|r| r.into_iter().map(|old| inv[old]).collect())
        .collect();
    MapLayout {
        map: map.to_string(),
        area_name: b.area_name.clone(),
        block: block.to_string(),
        meta: *meta,
        objects,
        rows,
    }
}
