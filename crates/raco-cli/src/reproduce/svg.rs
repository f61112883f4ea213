//! The report's figures as SVG text: the residual histogram of Fig. 1 and the top-down panel
//! of Fig. 3 (which `raco-cli plot` draws too).
//!
//! Every figure is one column wide: `width="252pt"` (3.5 in) over a viewBox of the same 252
//! units, so one unit is one point at that width, and no text is smaller than [`FONT_PT`]
//! (8 pt). Elements a reader (or a test) looks for carry classes: `tick-label x|y`, `grid`,
//! `legend-item` (with `data-kind` = `area`, `line` or `marker`), `legend-glyph`,
//! `legend-entry`, `scale-bar`, `north-arrow`, and the markers `marker-g0`,
//! `marker-corrected-goal`, `marker-handoff`, `marker-start`, `marker-stop-base`,
//! `marker-stop-raco`.

use std::fmt::Write as _;

use crate::table::esc;

/// The figures' width: one column, 3.5 in, in points (= viewBox units).
pub const WIDTH_PT: f64 = 252.0;
/// The smallest text of any figure, in points at [`WIDTH_PT`].
pub const FONT_PT: f64 = 8.0;
/// The families the figures ask for (render.rs resolves them against the system fonts).
const FONT_FAMILY: &str = "DejaVu Sans, Liberation Sans, Arial, Helvetica, sans-serif";

/// The opening tag of a one-column figure `h` points tall.
fn open(h: f64, label: &str) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH_PT}pt\" height=\"{h}pt\" viewBox=\"0 0 {WIDTH_PT} {h}\" font-family=\"{FONT_FAMILY}\" font-size=\"{FONT_PT}\" role=\"img\" aria-label=\"{}\">\n<rect x=\"0\" y=\"0\" width=\"{WIDTH_PT}\" height=\"{h}\" fill=\"#ffffff\"/>\n",
        esc(label)
    )
}

/// The largest of 1, 2 and 5 × 10^k at most `x` (x > 0).
fn nice_floor(x: f64) -> f64 {
    let p = 10f64.powf(x.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * p)
        .find(|v| *v <= x)
        .unwrap_or(p)
}

/// The y-axis of `max` counts: (top, step) with at most 5 steps of 1, 2 or 5 × 10^k.
fn count_axis(max: usize) -> (usize, usize) {
    let max = max.max(1);
    let step = if max <= 5 {
        1
    } else {
        let raw = max as f64 / 5.0;
        let p = 10f64.powf(raw.log10().floor());
        let s = [1.0, 2.0, 5.0, 10.0]
            .into_iter()
            .map(|m| m * p)
            .find(|v| *v >= raw)
            .unwrap_or(10.0 * p);
        s.round().max(1.0) as usize
    };
    (max.div_ceil(step) * step, step)
}

/// One histogram series: (name, colour, counts per bin; the last bin is the overflow bin).
pub type Series<'a> = (&'a str, &'a str, &'a [usize]);

/// How the overflow bin is drawn: the y-axis is scaled to the bins below it, and an overflow
/// bar taller than the axis is cut at the top (a break mark) with its count printed above.
pub const OVERFLOW_RULE: &str = "the y-axis is scaled to the bins below the last (≥) bin; a last-bin bar taller than the axis is cut at the top, marked with a white break, and its count is printed above it";

/// Histogram of final-to-target residuals (Fig. 1): one series per method, the 20–35 m band
/// shaded, the last bin (≥ its lower edge) set apart by a gap.
pub fn residual_histogram(series: &[Series<'_>], bin_m: f64) -> String {
    let (w, h) = (WIDTH_PT, 184.0);
    let (l, r, t, b) = (34.0, 6.0, 34.0, 30.0);
    let bins = series.first().map_or(0, |s| s.2.len()).max(2);
    let regular = bins - 1;
    let reg_max = series
        .iter()
        .flat_map(|s| s.2.iter().take(regular))
        .copied()
        .max()
        .unwrap_or(0);
    let (top, step) = count_axis(reg_max);
    let gap = 4.0;
    let pw = (w - l - r - gap) / bins as f64;
    let bin_x = |i: usize| l + i as f64 * pw + if i >= regular { gap } else { 0.0 };
    let y0 = h - b;
    let y = |c: f64| y0 - (y0 - t) * (c / top as f64).min(1.0);
    let mut s = open(h, "Fig. 1: final-to-target residual histogram");
    // The near-miss band, behind everything.
    let bx = |m: f64| l + (m / bin_m) * pw;
    let _ = writeln!(
        s,
        "<rect class=\"band\" x=\"{:.2}\" y=\"{t}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"#fde9b8\"/>",
        bx(20.0),
        bx(35.0) - bx(20.0),
        y0 - t
    );
    // Grid and y ticks.
    let mut c = 0;
    while c <= top {
        let yy = y(c as f64);
        let _ = writeln!(
            s,
            "<line class=\"grid\" x1=\"{l}\" y1=\"{yy:.2}\" x2=\"{:.2}\" y2=\"{yy:.2}\" stroke=\"#d9d9d9\" stroke-width=\"0.5\"/><line x1=\"{:.2}\" y1=\"{yy:.2}\" x2=\"{l}\" y2=\"{yy:.2}\" stroke=\"#000\" stroke-width=\"0.6\"/><text class=\"tick-label y\" x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"end\">{c}</text>",
            w - r,
            l - 2.5,
            l - 4.0,
            yy + 2.8
        );
        c += step;
    }
    // Bars.
    let k = series.len().max(1) as f64;
    for (si, (_, color, counts)) in series.iter().enumerate() {
        for (i, n) in counts.iter().enumerate() {
            if *n == 0 {
                continue;
            }
            let x = bin_x(i) + si as f64 * pw / k;
            let bw = pw / k - 0.3;
            let yy = y(*n as f64);
            let _ = writeln!(
                s,
                "<rect class=\"bar\" x=\"{x:.2}\" y=\"{yy:.2}\" width=\"{bw:.2}\" height=\"{:.2}\" fill=\"{color}\"/>",
                y0 - yy
            );
            if *n > top {
                // Cut: a white break across the bar and the true count above it.
                let _ = writeln!(
                    s,
                    "<path class=\"break\" d=\"M{:.2},{:.2}L{:.2},{:.2}M{:.2},{:.2}L{:.2},{:.2}\" stroke=\"#fff\" stroke-width=\"1\"/><text class=\"overflow-count\" x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"end\" fill=\"{color}\">{n}</text>",
                    x - 0.5,
                    t + 9.0,
                    x + bw + 0.5,
                    t + 6.0,
                    x - 0.5,
                    t + 12.0,
                    x + bw + 0.5,
                    t + 9.0,
                    w - r,
                    t - 2.0 - 9.0 * (k - 1.0 - si as f64)
                );
            }
        }
    }
    // Axes and x ticks: every 20 m, and the overflow bin.
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"{y0}\" x2=\"{:.2}\" y2=\"{y0}\" stroke=\"#000\" stroke-width=\"0.8\"/><line x1=\"{l}\" y1=\"{t}\" x2=\"{l}\" y2=\"{y0}\" stroke=\"#000\" stroke-width=\"0.8\"/>",
        w - r
    );
    let every = ((20.0 / bin_m).round() as usize).max(1);
    for i in (0..regular).step_by(every) {
        let x = bin_x(i);
        let _ = writeln!(
            s,
            "<line x1=\"{x:.2}\" y1=\"{y0}\" x2=\"{x:.2}\" y2=\"{:.2}\" stroke=\"#000\" stroke-width=\"0.6\"/><text class=\"tick-label x\" x=\"{x:.2}\" y=\"{:.2}\" text-anchor=\"middle\">{:.0}</text>",
            y0 + 2.5,
            y0 + 10.5,
            i as f64 * bin_m
        );
    }
    let _ = writeln!(
        s,
        "<text class=\"tick-label x\" x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\">≥{:.0}</text>",
        bin_x(regular) + pw / 2.0,
        y0 + 10.5,
        regular as f64 * bin_m
    );
    let _ = writeln!(
        s,
        "<text class=\"axis-label x\" x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\">final-to-target residual (m; {bin_m:.0} m bins)</text><text class=\"axis-label y\" x=\"9\" y=\"{:.2}\" transform=\"rotate(-90 9 {:.2})\" text-anchor=\"middle\">episodes (count)</text>",
        (l + w - r) / 2.0,
        h - 4.0,
        (t + y0) / 2.0,
        (t + y0) / 2.0
    );
    // Legend: one row above the plot, areas as squares.
    let mut x = 4.0;
    let band = ("20–35 m band", "#fde9b8");
    let entries: Vec<(&str, &str)> = series
        .iter()
        .map(|(n, c, _)| (*n, *c))
        .chain([band])
        .collect();
    for (name, color) in entries {
        let _ = writeln!(
            s,
            "<g class=\"legend-item\" data-kind=\"area\"><rect class=\"legend-glyph\" x=\"{x:.2}\" y=\"5\" width=\"7\" height=\"7\" fill=\"{color}\" stroke=\"#555\" stroke-width=\"0.3\"/><text class=\"legend-entry\" x=\"{:.2}\" y=\"11.5\">{}</text></g>",
            x + 9.0,
            esc(name)
        );
        x += 9.0 + text_width(name) + 8.0;
    }
    s.push_str("</svg>");
    s
}

/// A generous estimate of the width of `text` at [`FONT_PT`] (DejaVu Sans is about 0.6 em a
/// character on average), for laying out legend rows.
fn text_width(text: &str) -> f64 {
    text.chars().count() as f64 * FONT_PT * 0.62
}

/// One object of a top-down panel: (footprint polygon or box corners, is_target,
/// is_hard_distractor, is_anchor).
pub type PanelObject = (Vec<[f64; 2]>, bool, bool, bool);

/// Everything one top-down panel draws, in world metres (x east, y north).
pub struct Panel<'a> {
    /// The header lines: the title (9 pt), then the 8 pt lines under it.
    pub title: String,
    pub lines: Vec<String>,
    pub objects: Vec<PanelObject>,
    pub target_xy: [f64; 2],
    /// Zone: a circle (centre, radius) or rings (contour buffer).
    pub zone_circle: Option<([f64; 2], f64)>,
    pub zone_rings: Vec<Vec<[f64; 2]>>,
    pub base: &'a [[f64; 3]],
    pub raco: &'a [[f64; 3]],
    /// The backbone's coarse goal.
    pub g0: [f64; 2],
    /// The goal after the pre-stage correction (g0 where it did not act).
    pub corrected_goal: [f64; 2],
    /// Where stage 1 handed over to stage 2.
    pub handoff: [f64; 2],
}

/// The map square of a panel: `span` metres from (`ox`, `oy`) drawn in `size` points from
/// (`x0`, `y0`), the top-left corner.
struct Frame {
    x0: f64,
    y0: f64,
    size: f64,
    ox: f64,
    oy: f64,
    span: f64,
}

impl Frame {
    /// The view that holds the target, every goal and both trajectories, with a margin.
    fn new(p: &Panel<'_>, y0: f64) -> Frame {
        let mut pts: Vec<[f64; 2]> = vec![p.target_xy, p.g0, p.corrected_goal, p.handoff];
        pts.extend(p.base.iter().map(|q| [q[0], q[1]]));
        pts.extend(p.raco.iter().map(|q| [q[0], q[1]]));
        let (mut x0, mut ya, mut x1, mut yb) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for q in pts.iter().filter(|q| q[0].is_finite() && q[1].is_finite()) {
            x0 = x0.min(q[0]);
            ya = ya.min(q[1]);
            x1 = x1.max(q[0]);
            yb = yb.max(q[1]);
        }
        if x0 > x1 {
            (x0, ya, x1, yb) = (0.0, 0.0, 0.0, 0.0);
        }
        let pad = 40.0;
        let span = ((x1 - x0).max(yb - ya) + 2.0 * pad).max(100.0);
        let (cx, cy) = ((x0 + x1) / 2.0, (ya + yb) / 2.0);
        Frame {
            x0: 4.0,
            y0,
            size: WIDTH_PT - 8.0,
            ox: cx - span / 2.0,
            oy: cy - span / 2.0,
            span,
        }
    }

    /// Points a metre.
    fn k(&self) -> f64 {
        self.size / self.span
    }

    fn sx(&self, x: f64) -> f64 {
        self.x0 + (x - self.ox) * self.k()
    }

    fn sy(&self, y: f64) -> f64 {
        self.y0 + self.size - (y - self.oy) * self.k()
    }

    fn inside(&self, q: &[f64; 2]) -> bool {
        q[0] >= self.ox
            && q[0] <= self.ox + self.span
            && q[1] >= self.oy
            && q[1] <= self.oy + self.span
    }

    fn points(&self, ring: &[[f64; 2]]) -> String {
        ring.iter()
            .map(|q| format!("{:.2},{:.2}", self.sx(q[0]), self.sy(q[1])))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// A stable id for the panel's clip path, unique among the figures of one page (FNV-1a of the
/// header text).
fn clip_id(p: &Panel<'_>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in p
        .title
        .bytes()
        .chain(p.lines.iter().flat_map(|l| l.bytes()))
    {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("map{h:016x}")
}

/// The marker shapes, shared by the map and its legend so that each legend glyph is drawn as
/// what it stands for.
#[derive(Clone, Copy)]
enum Marker {
    Start,
    G0,
    Corrected,
    Handoff,
    StopBase,
    StopRaco,
}

impl Marker {
    fn class(self) -> &'static str {
        match self {
            Marker::Start => "marker-start",
            Marker::G0 => "marker-g0",
            Marker::Corrected => "marker-corrected-goal",
            Marker::Handoff => "marker-handoff",
            Marker::StopBase => "marker-stop-base",
            Marker::StopRaco => "marker-stop-raco",
        }
    }

    /// The marker centred on (`x`, `y`), with `class` (and `extra` classes).
    fn draw(self, s: &mut String, x: f64, y: f64, extra: &str) {
        let c = format!("{}{extra}", self.class());
        let _ = match self {
            Marker::Start => writeln!(
                s,
                "<rect class=\"{c}\" x=\"{:.2}\" y=\"{:.2}\" width=\"5\" height=\"5\" fill=\"#000\"/>",
                x - 2.5,
                y - 2.5
            ),
            // An open ring drawn last and larger than the cross, so that the corrected goal
            // (and the handoff) never hide g0 where they coincide.
            Marker::G0 => writeln!(
                s,
                "<circle class=\"{c}\" cx=\"{x:.2}\" cy=\"{y:.2}\" r=\"5\" fill=\"none\" stroke=\"#ff7f0e\" stroke-width=\"1.4\"/>"
            ),
            Marker::Corrected => writeln!(
                s,
                "<path class=\"{c}\" d=\"M{:.2},{:.2}L{:.2},{:.2}M{:.2},{:.2}L{:.2},{:.2}\" stroke=\"#9467bd\" stroke-width=\"1.5\"/>",
                x - 3.2,
                y - 3.2,
                x + 3.2,
                y + 3.2,
                x - 3.2,
                y + 3.2,
                x + 3.2,
                y - 3.2
            ),
            Marker::Handoff => writeln!(
                s,
                "<path class=\"{c}\" d=\"M{x:.2},{:.2}L{:.2},{y:.2}L{x:.2},{:.2}L{:.2},{y:.2}Z\" fill=\"#17becf\" stroke=\"#0b5f67\" stroke-width=\"0.5\"/>",
                y - 3.0,
                x + 3.0,
                y + 3.0,
                x - 3.0
            ),
            Marker::StopBase => writeln!(
                s,
                "<circle class=\"{c}\" cx=\"{x:.2}\" cy=\"{y:.2}\" r=\"2.6\" fill=\"#7f7f7f\" stroke=\"#fff\" stroke-width=\"0.5\"/>"
            ),
            Marker::StopRaco => writeln!(
                s,
                "<path class=\"{c}\" d=\"M{x:.2},{:.2}L{:.2},{:.2}L{:.2},{:.2}Z\" fill=\"#d62728\" stroke=\"#fff\" stroke-width=\"0.5\"/>",
                y - 3.4,
                x + 3.2,
                y + 2.4,
                x - 3.2,
                y + 2.4
            ),
        };
    }
}

/// Line styles of the map (and their legend glyphs): (stroke, width, dash).
const ZONE_LINE: (&str, f64, &str) = ("#2ca02c", 1.0, "3 2");
const BASE_LINE: (&str, f64, &str) = ("#7f7f7f", 2.0, "3 1.5");
const RACO_LINE: (&str, f64, &str) = ("#d62728", 1.0, "");

fn stroke_attrs((color, width, dash): (&str, f64, &str)) -> String {
    let dash = if dash.is_empty() {
        String::new()
    } else {
        format!(" stroke-dasharray=\"{dash}\"")
    };
    format!("fill=\"none\" stroke=\"{color}\" stroke-width=\"{width}\"{dash}")
}

/// Footprint styles: (fill, stroke, stroke width). The fills are opaque (#2ca02c, #f4a3a3,
/// #aec7e8, #e0e0e0 at 80% over the map's #fafafa): the figures use no opacity and one font face
/// (no bold), since svg2pdf 0.13 writes a page's graphics states and fonts in hash order, which
/// made the PDF bytes differ from run to run.
const TARGET_AREA: (&str, &str, f64) = ("#55b255", "#145214", 0.4);
const DISTRACTOR_AREA: (&str, &str, f64) = ("#f5b4b4", "#c0392b", 0.4);
const ANCHOR_AREA: (&str, &str, f64) = ("#bdd1ec", "#1f77b4", 1.4);
const OTHER_AREA: (&str, &str, f64) = ("#e5e5e5", "#999999", 0.4);

/// The height of the panel's header band for `lines` lines under the title.
fn header_h(lines: usize) -> f64 {
    12.0 + 10.0 * lines as f64 + 3.0
}

/// The legend's entries: (kind, text).
const LEGEND: [(&str, &str); 13] = [
    ("area", "target footprint"),
    ("area", "hard distractor"),
    ("area", "RACO anchor"),
    ("area", "other object"),
    ("line", "inspection zone"),
    ("line", "base flight"),
    ("line", "RACO flight"),
    ("marker", "start"),
    ("marker", "coarse goal g0"),
    ("marker", "corrected goal"),
    ("marker", "handoff"),
    ("marker", "stop, base"),
    ("marker", "stop, RACO"),
];

const LEGEND_ROW: f64 = 11.0;

/// One episode's top-down map: footprints (target, hard distractors, anchors, the rest), the
/// inspection zone, both flights, the goals, the handoff and both stops, with a scale bar, a
/// north arrow and a legend, one column wide.
pub fn panel_svg(p: &Panel<'_>) -> String {
    let top = header_h(p.lines.len());
    let f = Frame::new(p, top);
    let rows = LEGEND.len().div_ceil(2) as f64;
    let legend_y = top + f.size + 6.0;
    let h = (legend_y + rows * LEGEND_ROW + 2.0).ceil();
    let mut s = open(h, &p.title);
    let _ = writeln!(
        s,
        "<text class=\"title\" x=\"4\" y=\"10\" font-size=\"9\">{}</text>",
        esc(&p.title)
    );
    for (i, l) in p.lines.iter().enumerate() {
        let _ = writeln!(
            s,
            "<text class=\"subtitle\" x=\"4\" y=\"{:.1}\">{}</text>",
            21.0 + 10.0 * i as f64,
            esc(l)
        );
    }
    let id = clip_id(p);
    let _ = writeln!(
        s,
        "<defs><clipPath id=\"{id}\"><rect x=\"{}\" y=\"{top}\" width=\"{}\" height=\"{}\"/></clipPath></defs>\n<rect class=\"map\" x=\"{}\" y=\"{top}\" width=\"{}\" height=\"{}\" fill=\"#fafafa\" stroke=\"#555\" stroke-width=\"0.5\"/>\n<g clip-path=\"url(#{id})\">",
        f.x0, f.size, f.size, f.x0, f.size, f.size
    );
    objects(&mut s, &f, &p.objects);
    zone(&mut s, &f, p);
    flights(&mut s, &f, p);
    markers(&mut s, &f, p);
    s.push_str("</g>\n");
    scale_bar(&mut s, &f);
    north_arrow(&mut s, &f);
    legend(&mut s, legend_y);
    s.push_str("</svg>");
    s
}

/// The objects in view: target green, hard distractors red, anchors with a thick blue outline.
fn objects(s: &mut String, f: &Frame, objects: &[PanelObject]) {
    for (ring, target, hard, anchor) in objects {
        if !ring.iter().any(|q| f.inside(q)) {
            continue;
        }
        let (fill, stroke, sw) = match (target, hard, anchor) {
            (true, _, _) => TARGET_AREA,
            (_, true, _) => DISTRACTOR_AREA,
            (_, _, true) => ANCHOR_AREA,
            _ => OTHER_AREA,
        };
        // Anchors keep a thick blue outline even when they are also hard distractors.
        let (stroke, sw) = if *anchor {
            (ANCHOR_AREA.1, ANCHOR_AREA.2)
        } else {
            (stroke, sw)
        };
        let _ = writeln!(
            s,
            "<polygon points=\"{}\" fill=\"{fill}\" stroke=\"{stroke}\" stroke-width=\"{sw}\"/>",
            f.points(ring)
        );
    }
}

/// The zone, dashed green: a circle or the contour and its buffer rings.
fn zone(s: &mut String, f: &Frame, p: &Panel<'_>) {
    let a = stroke_attrs(ZONE_LINE);
    if let Some((c, r)) = p.zone_circle {
        let _ = writeln!(
            s,
            "<circle class=\"zone\" cx=\"{:.2}\" cy=\"{:.2}\" r=\"{:.2}\" {a}/>",
            f.sx(c[0]),
            f.sy(c[1]),
            r * f.k()
        );
    }
    for ring in &p.zone_rings {
        let _ = writeln!(
            s,
            "<polygon class=\"zone\" points=\"{}\" {a}/>",
            f.points(ring)
        );
    }
}

/// Both flights: base grey, wide and dashed (under), RACO red and thin (over).
fn flights(s: &mut String, f: &Frame, p: &Panel<'_>) {
    for (traj, style, class) in [
        (p.base, BASE_LINE, "flight-base"),
        (p.raco, RACO_LINE, "flight-raco"),
    ] {
        let line = traj
            .iter()
            .map(|q| format!("{:.2},{:.2}", f.sx(q[0]), f.sy(q[1])))
            .collect::<Vec<_>>()
            .join(" ");
        let _ = writeln!(
            s,
            "<polyline class=\"{class}\" points=\"{line}\" {} stroke-linejoin=\"round\"/>",
            stroke_attrs(style)
        );
    }
}

/// The markers, in the order that keeps each visible: stops, start, handoff, the corrected
/// goal (a cross), and g0 last (an open ring around wherever the others are).
fn markers(s: &mut String, f: &Frame, p: &Panel<'_>) {
    let at = |q: [f64; 2]| (f.sx(q[0]), f.sy(q[1]));
    if let Some(e) = p.base.last() {
        let (x, y) = at([e[0], e[1]]);
        Marker::StopBase.draw(s, x, y, "");
    }
    if let Some(e) = p.raco.last() {
        let (x, y) = at([e[0], e[1]]);
        Marker::StopRaco.draw(s, x, y, "");
    }
    if let Some(q) = p.base.first() {
        let (x, y) = at([q[0], q[1]]);
        Marker::Start.draw(s, x, y, "");
    }
    for (m, q) in [
        (Marker::Handoff, p.handoff),
        (Marker::Corrected, p.corrected_goal),
        (Marker::G0, p.g0),
    ] {
        let (x, y) = at(q);
        m.draw(s, x, y, "");
    }
}

/// The longest of 1, 2, 5 × 10^k metres at most a quarter of the view, bottom left of the map.
fn scale_bar(s: &mut String, f: &Frame) {
    let m = nice_floor(f.span / 4.0);
    let len = m * f.k();
    let (x, y) = (f.x0 + 6.0, f.y0 + f.size - 6.0);
    let _ = writeln!(
        s,
        "<g class=\"scale-bar\" data-metres=\"{m}\"><rect x=\"{:.2}\" y=\"{:.2}\" width=\"{:.2}\" height=\"16\" fill=\"#fff\"/><path d=\"M{x:.2},{:.2}L{x:.2},{y:.2}L{:.2},{y:.2}L{:.2},{:.2}\" fill=\"none\" stroke=\"#000\" stroke-width=\"1.2\"/><text x=\"{:.2}\" y=\"{:.2}\" text-anchor=\"middle\">{m} m</text></g>",
        x - 3.0,
        y - 13.0,
        len + 6.0,
        y - 3.0,
        x + len,
        x + len,
        y - 3.0,
        x + len / 2.0,
        y - 3.5
    );
}

/// North (+y of the map frame) at the top right of the map.
fn north_arrow(s: &mut String, f: &Frame) {
    let (x, y) = (f.x0 + f.size - 10.0, f.y0 + 6.0);
    let _ = writeln!(
        s,
        "<g class=\"north-arrow\"><rect x=\"{:.2}\" y=\"{:.2}\" width=\"14\" height=\"24\" fill=\"#fff\"/><path d=\"M{x:.2},{y:.2}L{:.2},{:.2}L{x:.2},{:.2}L{:.2},{:.2}Z\" fill=\"#000\"/><text x=\"{x:.2}\" y=\"{:.2}\" text-anchor=\"middle\">N</text></g>",
        x - 7.0,
        y - 2.0,
        x + 4.0,
        y + 10.0,
        y + 7.5,
        x - 4.0,
        y + 10.0,
        y + 19.0
    );
}

/// The legend under the map, two columns; each glyph is drawn as what it stands for: areas as
/// squares in the footprint's style, lines as line segments in the line's style, markers as
/// the marker itself.
fn legend(s: &mut String, y0: f64) {
    let half = LEGEND.len().div_ceil(2);
    for (i, (kind, name)) in LEGEND.iter().enumerate() {
        let x = 6.0 + (i / half) as f64 * (WIDTH_PT / 2.0);
        let y = y0 + (i % half) as f64 * LEGEND_ROW + 8.0;
        let (gx, gy) = (x + 5.0, y - 3.0);
        let _ = write!(s, "<g class=\"legend-item\" data-kind=\"{kind}\">");
        let area = |s: &mut String, (fill, stroke, sw): (&str, &str, f64)| {
            let _ = write!(
                s,
                "<rect class=\"legend-glyph\" x=\"{:.2}\" y=\"{:.2}\" width=\"7\" height=\"7\" fill=\"{fill}\" stroke=\"{stroke}\" stroke-width=\"{sw}\"/>",
                gx - 3.5,
                gy - 3.5
            );
        };
        let line = |s: &mut String, style| {
            let _ = write!(
                s,
                "<line class=\"legend-glyph\" x1=\"{:.2}\" y1=\"{gy:.2}\" x2=\"{:.2}\" y2=\"{gy:.2}\" {}/>",
                gx - 5.0,
                gx + 5.0,
                stroke_attrs(style)
            );
        };
        match *name {
            "target footprint" => area(s, TARGET_AREA),
            "hard distractor" => area(s, DISTRACTOR_AREA),
            "RACO anchor" => area(s, ANCHOR_AREA),
            "other object" => area(s, OTHER_AREA),
            "inspection zone" => line(s, ZONE_LINE),
            "base flight" => line(s, BASE_LINE),
            "RACO flight" => line(s, RACO_LINE),
            other => {
                let m = match other {
                    "start" => Marker::Start,
                    "coarse goal g0" => Marker::G0,
                    "corrected goal" => Marker::Corrected,
                    "handoff" => Marker::Handoff,
                    "stop, base" => Marker::StopBase,
                    _ => Marker::StopRaco,
                };
                let mut g = String::new();
                m.draw(&mut g, gx, gy, " legend-glyph");
                s.push_str(g.trim_end());
            }
        }
        let _ = writeln!(
            s,
            "<text class=\"legend-entry\" x=\"{:.2}\" y=\"{y:.2}\">{}</text></g>",
            x + 13.0,
            esc(name)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_has_ticks_band_bars_and_a_cut_overflow_bar() {
        let svg = residual_histogram(&[("base", "#777", &[1, 2, 3, 0, 50])], 5.0);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert!(svg.contains("20–35 m band"));
        assert!(svg.contains("width=\"252pt\""));
        // Axis 0..3 in steps of 1: four ticks and grid lines; the 50 is cut and printed.
        assert_eq!(svg.matches("class=\"tick-label y\"").count(), 4);
        assert_eq!(svg.matches("class=\"grid\"").count(), 4);
        assert!(svg.contains(">50</text>") && svg.contains("class=\"break\""));
        assert!(svg.contains(">≥20</text>"));
    }

    #[test]
    fn count_axes_are_round() {
        assert_eq!(count_axis(0), (1, 1));
        assert_eq!(count_axis(3), (3, 1));
        assert_eq!(count_axis(7), (8, 2));
        assert_eq!(count_axis(23), (25, 5));
        assert_eq!(count_axis(140), (150, 50));
        assert_eq!(nice_floor(30.0), 20.0);
        assert_eq!(nice_floor(60.0), 50.0);
    }

    #[test]
    fn panel_draws_every_marker_and_legend_glyph_by_kind() {
        let traj = [[0.0, 0.0, 50.0], [100.0, 100.0, 50.0]];
        let p = Panel {
            title: "t".into(),
            lines: vec!["a".into(), "b".into()],
            objects: vec![(
                vec![[90.0, 90.0], [95.0, 90.0], [95.0, 95.0]],
                true,
                false,
                false,
            )],
            target_xy: [92.0, 92.0],
            zone_circle: Some(([92.0, 92.0], 20.0)),
            zone_rings: Vec::new(),
            base: &traj,
            raco: &traj,
            g0: [80.0, 80.0],
            corrected_goal: [80.0, 80.0],
            handoff: [80.0, 80.0],
        };
        let svg = panel_svg(&p);
        for m in [
            "marker-start",
            "marker-g0",
            "marker-corrected-goal",
            "marker-handoff",
            "marker-stop-base",
            "marker-stop-raco",
        ] {
            // Once on the map, once in the legend.
            assert_eq!(svg.matches(&format!("class=\"{m}")).count(), 2, "{m}");
        }
        // g0 is drawn after the corrected goal, so it stays visible on top of it.
        let g0 = svg.find("class=\"marker-g0\"").unwrap_or(0);
        let cg = svg
            .find("class=\"marker-corrected-goal\"")
            .unwrap_or(usize::MAX);
        assert!(cg < g0);
        assert_eq!(svg.matches("data-kind=\"line\"").count(), 3);
        assert_eq!(svg.matches("<line class=\"legend-glyph\"").count(), 3);
        assert_eq!(svg.matches("data-kind=\"area\"").count(), 4);
        assert!(svg.contains("class=\"scale-bar\"") && svg.contains("class=\"north-arrow\""));
    }
}
