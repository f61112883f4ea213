//! Cars and parking lots: lots filled with rows of cars (back-to-back 6 m slots between 6 m
//! aisles), rows of cars parked along the kerbs of the street grid, and lone cars on tiny maps.
//! Cars stand about 5–6 m apart, so same-category neighbours are everywhere.

use std::f64::consts::FRAC_PI_2;

use crate::model::ObjectType;

use super::appearance::{self as ap, Attrs};
use super::layout::Builder;
use super::sizes::BoxSize;
use crate::geometry::{self as geom, P2};

impl Builder {
    pub(super) fn place_lot(&mut self, respect_streets: bool, max_frac: f64) -> bool {
        let limit = max_frac * self.w().min(self.h());
        for _ in 0..40 {
            let Some(sz) = self.sizes.sample(ObjectType::Parking, limit, &mut self.rng) else {
                return false;
            };
            // Enlarged (never shrunk) so that at least one row of cars fits.
            let (lu, lv) = (sz.len.max(12.0), sz.wid.max(8.0));
            let ang = self.grid_angle() + self.rng.normal() * 0.03;
            let c = self.random_point(lu / 2.0 + 1.0);
            let poly = geom::rect(c, lu, lv, ang);
            if self.fits(&poly, ObjectType::Parking, None, respect_streets) {
                let surface = ap::parking_surface(&mut self.rng);
                let cover = ap::parking_cover(&mut self.rng);
                let attrs: Attrs = [("surface", surface), ("cover", cover)]
                    .into_iter()
                    .collect();
                let lot = self.add(ObjectType::Parking, poly, sz.height, attrs);
                self.fill_lot(lot, c, lu, lv, ang);
                return true;
            }
        }
        false
    }

    fn car_attrs(&mut self, sz: &BoxSize, row_colour: &'static str) -> Attrs {
        let colour = if self.rng.bernoulli(0.5) {
            row_colour
        } else {
            ap::car_colour(&mut self.rng)
        };
        let body = ap::car_body(sz.len, &mut self.rng);
        [("colour", colour), ("body", body)].into_iter().collect()
    }

    fn push_row(&mut self, row: Vec<usize>) {
        if row.is_empty() {
            return;
        }
        let r = self.rows.len();
        for (i, &id) in row.iter().enumerate() {
            self.objs[id].row = Some((r, i));
        }
        self.rows.push(row);
    }

    /// Rows of cars across the lot: back-to-back pairs of 6 m slots separated by 6 m aisles.
    fn fill_lot(&mut self, lot: usize, c: P2, lu: f64, lv: f64, ang: f64) {
        let (u, n) = ([ang.cos(), ang.sin()], [-ang.sin(), ang.cos()]);
        let occupancy = self.rng.range(0.55, 0.95);
        let lot_poly = self.objs[lot].poly.clone();
        let mut v = -lv / 2.0 + 0.6;
        let mut band = 0;
        while v + 6.0 <= lv / 2.0 - 0.6 {
            let centre_v = v + 3.0;
            let row_colour = ap::car_colour(&mut self.rng);
            let mut row = Vec::new();
            let mut cur = -lu / 2.0 + 0.6;
            while let Some(sz) = self.sizes.sample(ObjectType::Car, 5.6, &mut self.rng) {
                if cur + sz.wid > lu / 2.0 - 0.6 {
                    break;
                }
                if self.rng.bernoulli(occupancy) {
                    let cu = cur + sz.wid / 2.0;
                    let cv = centre_v + self.rng.range(-0.2, 0.2);
                    let centre = [c[0] + u[0] * cu + n[0] * cv, c[1] + u[1] * cu + n[1] * cv];
                    let poly = geom::rect(
                        centre,
                        sz.len,
                        sz.wid,
                        ang + FRAC_PI_2 + self.rng.normal() * 0.02,
                    );
                    if geom::inside_with_margin(&poly, &lot_poly, 0.3)
                        && self.fits(&poly, ObjectType::Car, Some(lot), false)
                    {
                        let attrs = self.car_attrs(&sz, row_colour);
                        let id = self.add(ObjectType::Car, poly, sz.height, attrs);
                        self.objs[id].container = Some(lot);
                        row.push(id);
                    }
                }
                cur += sz.wid + self.rng.range(0.5, 1.4);
            }
            self.push_row(row);
            v += 6.0 + if band % 2 == 0 { 0.6 } else { 6.0 };
            band += 1;
        }
    }

    /// One row of cars along the kerb of a street; returns how many were placed.
    pub(super) fn place_street_row(&mut self, max_n: usize) -> usize {
        if self.streets.is_empty() {
            return 0;
        }
        let si = self.rng.below(self.streets.len());
        let (a, u, n, len, width, angle) = {
            let s = &self.streets[si];
            (s.a, s.u, s.n, s.len, s.width, s.angle)
        };
        let side = if self.rng.bernoulli(0.5) { 1.0 } else { -1.0 };
        let offset = side * (width / 2.0 - 2.6);
        let want = (3 + self.rng.below(14)).min(max_n);
        let row_colour = ap::car_colour(&mut self.rng);
        let mut cursor = self.rng.range(0.0, len);
        let mut row = Vec::new();
        while row.len() < want {
            let Some(sz) = self.sizes.sample(ObjectType::Car, 8.5, &mut self.rng) else {
                break;
            };
            if cursor + sz.len > len - 1.0 {
                break;
            }
            if self.rng.bernoulli(0.12) {
                cursor += 5.0;
                continue;
            }
            let t = cursor + sz.len / 2.0;
            let centre = [
                a[0] + u[0] * t + n[0] * offset,
                a[1] + u[1] * t + n[1] * offset,
            ];
            let poly = geom::rect(centre, sz.len, sz.wid, angle + self.rng.normal() * 0.02);
            if self.fits(&poly, ObjectType::Car, None, true) {
                let attrs = self.car_attrs(&sz, row_colour);
                row.push(self.add(ObjectType::Car, poly, sz.height, attrs));
            }
            cursor += sz.len + self.rng.range(0.8, 2.2);
        }
        let k = row.len();
        self.push_row(row);
        k
    }

    /// A lone car anywhere free (fallback for tiny maps).
    pub(super) fn place_lone_car(&mut self) -> bool {
        for _ in 0..200 {
            let Some(sz) = self.sizes.sample(ObjectType::Car, 8.5, &mut self.rng) else {
                return false;
            };
            let c = self.random_point(5.0);
            let ang = self.grid_angle();
            let poly = geom::rect(c, sz.len, sz.wid, ang);
            if self.fits(&poly, ObjectType::Car, None, true) {
                let colour = ap::car_colour(&mut self.rng);
                let attrs = self.car_attrs(&sz, colour);
                let id = self.add(ObjectType::Car, poly, sz.height, attrs);
                self.push_row(vec![id]);
                return true;
            }
        }
        false
    }
}
