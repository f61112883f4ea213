//! The one 2-D geometry kit of the workspace.
//!
//! - `prim`: points, boxes, signed area, orientation, point in polygon, point–segment and
//!   polygon–polygon distances, line clipping.
//! - `contour`: footprint polygons: repair of invalid contours, exact point-to-polygon
//!   distance, the 20 m contour-buffer zone geometry.
//! - `shapes` and `grid`: the synthetic generator's rectangles, L-shapes and star polygons,
//!   and its placement index.
//!
//! geo does what it does here as we pin it: the buffer polygon (round joins) and the
//! sweep-line edge intersections of the simplicity test. The rest are hand formulas on
//! `[f64; 2]`, because geo's own compute differently and would move bytes: its signed area
//! shifts every vertex by the first, its point–segment distance goes through the cross
//! product, its convex hull (quickhull) orders vertices otherwise, its point in polygon is
//! robust on the boundary. The two point–segment distances ([`segment_distance_sq`] for the
//! zone rule, [`segment_distance`] with `hypot` for the generator) stay apart for the same
//! reason: each is pinned by its outputs.

mod contour;
mod grid;
mod prim;
mod shapes;

pub use contour::{
    BUFFER_TOLERANCE_M, ContourStatus, MAX_CONTOUR_VERTICES, MIN_AREA_M2, Ring, buffer_rings,
    convex_hull, footprint_box, in_buffer, is_simple, repair_contour,
};
pub use grid::Grid;
pub use prim::{
    Aabb, P2, aabb, aabb_gap, box_corners, clip_line, ensure_ccw, inside_with_margin, orient,
    point_in_polygon, polygon_clearance, segment_distance, segment_distance_sq, segments_distance,
    shoelace, within_bounds,
};
pub use shapes::{l_shape, rect, star_polygon};
