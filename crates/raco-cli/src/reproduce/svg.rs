//! The report's figures as inline SVG text: the residual histogram of Fig. 1 and the
//! top-down panel of Fig. 3.

use std::fmt::Write as _;

use crate::table::esc;

/// Histogram of final-to-target residuals (Fig. 1): one series per method, the 20–35 m band shaded.
pub fn residual_histogram(series: &[(&str, &str, &[usize])], bin_m: f64) -> String {
    let (w, h, l, r, t, b) = (560.0, 300.0, 50.0, 10.0, 30.0, 40.0);
    let bins = series.first().map_or(0, |s| s.2.len()).max(1);
    let max = series
        .iter()
        .flat_map(|s| s.2.iter())
        .copied()
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let pw = (w - l - r) / bins as f64;
    let y = |c: f64| t + (h - t - b) * (1.0 - c / max);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"10\">\n"
    );
    let bx = |m: f64| l + (m / bin_m) * pw;
    let _ = writeln!(
        s,
        "<rect x=\"{:.1}\" y=\"{t}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#fde9b8\"/><text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">20–35 m band</text>",
        bx(20.0),
        bx(35.0) - bx(20.0),
        h - t - b,
        (bx(20.0) + bx(35.0)) / 2.0,
        t - 4.0
    );
    let k = series.len().max(1) as f64;
    for (si, (_, color, counts)) in series.iter().enumerate() {
        for (i, c) in counts.iter().enumerate() {
            let x = l + i as f64 * pw + si as f64 * pw / k;
            let _ = writeln!(
                s,
                "<rect x=\"{x:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"{color}\"/>",
                y(*c as f64),
                pw / k - 0.5,
                (h - b) - y(*c as f64)
            );
        }
    }
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"{0}\" x2=\"{1}\" y2=\"{0}\" stroke=\"#000\"/><line x1=\"{l}\" y1=\"{t}\" x2=\"{l}\" y2=\"{0}\" stroke=\"#000\"/>",
        h - b,
        w - r
    );
    for i in (0..=bins).step_by(2) {
        let label = if i == bins - 1 {
            format!("≥{:.0}", i as f64 * bin_m)
        } else if i == bins {
            continue;
        } else {
            format!("{:.0}", i as f64 * bin_m)
        };
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{label}</text>",
            l + i as f64 * pw,
            h - b + 12.0
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">final-to-target residual (m, {bin_m:.0} m bins)</text><text x=\"12\" y=\"{:.1}\" transform=\"rotate(-90 12 {:.1})\" text-anchor=\"middle\">episodes</text>",
        (l + w - r) / 2.0,
        h - 8.0,
        (t + h - b) / 2.0,
        (t + h - b) / 2.0
    );
    let _ = writeln!(s, "<text x=\"{l}\" y=\"12\">0–{max:.0} episodes</text>");
    for (si, (name, color, _)) in series.iter().enumerate() {
        let x = w - r - 150.0;
        let yy = t + 8.0 + 14.0 * si as f64;
        let _ = writeln!(
            s,
            "<rect x=\"{x}\" y=\"{:.1}\" width=\"10\" height=\"10\" fill=\"{color}\"/><text x=\"{}\" y=\"{:.1}\">{}</text>",
            yy - 9.0,
            x + 14.0,
            yy,
            esc(name)
        );
    }
    s.push_str("</svg>");
    s
}

/// One object of a Fig. 3 panel: (footprint polygon or box corners, is_target,
/// is_hard_distractor, is_anchor).
pub type PanelObject = (Vec<[f64; 2]>, bool, bool, bool);

/// Everything one top-down panel of Fig. 3 draws, in world metres.
pub struct Panel<'a> {
    pub title: String,
    pub subtitle: String,
    pub objects: Vec<PanelObject>,
    pub target_xy: [f64; 2],
    /// Zone: a circle (centre, radius) or rings (contour buffer).
    pub zone_circle: Option<([f64; 2], f64)>,
    pub zone_rings: Vec<Vec<[f64; 2]>>,
    pub base: &'a [[f64; 3]],
    pub raco: &'a [[f64; 3]],
    pub g0: [f64; 2],
    pub stage1_goal: [f64; 2],
}

/// The panel's square view of the world: `span` metres from (`ox`, `oy`), drawn `k` pixels a
/// metre below a `top` band of text.
struct Frame {
    w: f64,
    h: f64,
    top: f64,
    ox: f64,
    oy: f64,
    span: f64,
    k: f64,
}

impl Frame {
    /// The view that holds the target, both goals and both trajectories, with a margin.
    fn new(p: &Panel<'_>) -> Frame {
        let (w, h) = (520.0f64, 520.0f64);
        let mut pts: Vec<[f64; 2]> = vec![p.target_xy, p.g0, p.stage1_goal];
        pts.extend(p.base.iter().map(|q| [q[0], q[1]]));
        pts.extend(p.raco.iter().map(|q| [q[0], q[1]]));
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for q in &pts {
            x0 = x0.min(q[0]);
            y0 = y0.min(q[1]);
            x1 = x1.max(q[0]);
            y1 = y1.max(q[1]);
        }
        let pad = 40.0;
        let span = ((x1 - x0).max(y1 - y0) + 2.0 * pad).max(100.0);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        Frame {
            w,
            h,
            top: 34.0,
            ox: cx - span / 2.0,
            oy: cy - span / 2.0,
            span,
            k: (w - 10.0) / span,
        }
    }

    fn sx(&self, x: f64) -> f64 {
        5.0 + (x - self.ox) * self.k
    }

    fn sy(&self, y: f64) -> f64 {
        let (h, top, w) = (self.h, self.top, self.w);
        top + (h - top - 5.0) - (y - self.oy) * self.k * (h - top - 5.0) / (w - 10.0)
    }

    fn inside(&self, q: &[f64; 2]) -> bool {
        q[0] >= self.ox
            && q[0] <= self.ox + self.span
            && q[1] >= self.oy
            && q[1] <= self.oy + self.span
    }

    fn points(&self, ring: &[[f64; 2]]) -> String {
        ring.iter()
            .map(|q| format!("{:.1},{:.1}", self.sx(q[0]), self.sy(q[1])))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

pub fn panel_svg(p: &Panel<'_>) -> String {
    let f = Frame::new(p);
    let (w, h, top) = (f.w, f.h, f.top);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{}\" viewBox=\"0 0 {w} {}\" font-family=\"sans-serif\" font-size=\"10\">\n<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{}\" fill=\"#fafafa\"/>\n<text x=\"5\" y=\"13\" font-size=\"12\">{}</text>\n<text x=\"5\" y=\"27\" font-size=\"11\">{}</text>\n",
        h + 40.0,
        h + 40.0,
        h + 40.0,
        esc(&p.title),
        esc(&p.subtitle)
    );
    let _ = writeln!(
        s,
        "<defs><clipPath id=\"c{0}\"><rect x=\"5\" y=\"{top}\" width=\"{1}\" height=\"{2}\"/></clipPath></defs><g clip-path=\"url(#c{0})\">",
        p.title.len() + p.objects.len(),
        w - 10.0,
        h - top - 5.0
    );
    objects(&mut s, &f, &p.objects);
    zone(&mut s, &f, p);
    flights(&mut s, &f, p);
    markers(&mut s, &f, p);
    s.push_str("</g>\n");
    legend(&mut s, &f);
    s.push_str("</svg>");
    s
}

/// The objects in view: target green, hard distractors red, anchors with a thick blue outline.
fn objects(s: &mut String, f: &Frame, objects: &[PanelObject]) {
    for (ring, target, hard, anchor) in objects {
        if !ring.iter().any(|q| f.inside(q)) {
            continue;
        }
        let (fill, stroke) = match (target, hard, anchor) {
            (true, _, _) => ("#2ca02c", "#145214"),
            (_, true, _) => ("#f4a3a3", "#c0392b"),
            (_, _, true) => ("#aec7e8", "#1f77b4"),
            _ => ("#e0e0e0", "#999"),
        };
        // Anchors keep a thick blue outline even when they are also hard distractors.
        let (stroke, sw) = if *anchor {
            ("#1f77b4", 2.5)
        } else {
            (stroke, 0.8)
        };
        let _ = writeln!(
            s,
            "<polygon points=\"{}\" fill=\"{fill}\" stroke=\"{stroke}\" stroke-width=\"{sw}\" fill-opacity=\"0.8\"/>",
            f.points(ring)
        );
    }
}

/// The zone, dashed green: a circle or the contour and its buffer rings.
fn zone(s: &mut String, f: &Frame, p: &Panel<'_>) {
    if let Some((c, r)) = p.zone_circle {
        let _ = writeln!(
            s,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{:.1}\" fill=\"none\" stroke=\"#2ca02c\" stroke-dasharray=\"4 3\" stroke-width=\"1.5\"/>",
            f.sx(c[0]),
            f.sy(c[1]),
            r * f.k
        );
    }
    for ring in &p.zone_rings {
        let _ = writeln!(
            s,
            "<polygon points=\"{}\" fill=\"none\" stroke=\"#2ca02c\" stroke-dasharray=\"4 3\" stroke-width=\"1.5\"/>",
            f.points(ring)
        );
    }
}

/// Both trajectories (base grey dashed, RACO red), each with a dot at its end.
fn flights(s: &mut String, f: &Frame, p: &Panel<'_>) {
    for (traj, color, width, dash) in [
        (p.base, "#7f7f7f", 4.0, " stroke-dasharray=\"6 3\""),
        (p.raco, "#d62728", 1.8, ""),
    ] {
        let line = traj
            .iter()
            .map(|q| format!("{:.1},{:.1}", f.sx(q[0]), f.sy(q[1])))
            .collect::<Vec<_>>()
            .join(" ");
        let _ = writeln!(
            s,
            "<polyline points=\"{line}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"{width}\"{dash}/>"
        );
        if let Some(e) = traj.last() {
            let _ = writeln!(
                s,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"4\" fill=\"{color}\"/>",
                f.sx(e[0]),
                f.sy(e[1])
            );
        }
    }
}

/// The start, the coarse goal g0 and the stage-1 goal (crosses), the target (a ring).
fn markers(s: &mut String, f: &Frame, p: &Panel<'_>) {
    let cross = |s: &mut String, q: [f64; 2], color: &str| {
        let (x, y) = (f.sx(q[0]), f.sy(q[1]));
        let _ = writeln!(
            s,
            "<path d=\"M{:.1},{:.1}L{:.1},{:.1}M{:.1},{:.1}L{:.1},{:.1}\" stroke=\"{color}\" stroke-width=\"2.5\"/>",
            x - 6.0,
            y - 6.0,
            x + 6.0,
            y + 6.0,
            x - 6.0,
            y + 6.0,
            x + 6.0,
            y - 6.0
        );
    };
    if let Some(q) = p.base.first() {
        let _ = writeln!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"8\" height=\"8\" fill=\"#000\"/><text x=\"{:.1}\" y=\"{:.1}\">start</text>",
            f.sx(q[0]) - 4.0,
            f.sy(q[1]) - 4.0,
            f.sx(q[0]) + 6.0,
            f.sy(q[1]) - 6.0
        );
    }
    cross(s, p.g0, "#ff7f0e");
    cross(s, p.stage1_goal, "#9467bd");
    let _ = writeln!(
        s,
        "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"5\" fill=\"none\" stroke=\"#145214\" stroke-width=\"2\"/>",
        f.sx(p.target_xy[0]),
        f.sy(p.target_xy[1])
    );
}

/// The legend under the panel and its scale.
fn legend(s: &mut String, f: &Frame) {
    let (w, h) = (f.w, f.h);
    let legend = [
        ("#2ca02c", "target (zone dashed)"),
        ("#f4a3a3", "hard distractor"),
        ("#aec7e8", "RACO anchor"),
        ("#7f7f7f", "base trajectory"),
        ("#d62728", "RACO trajectory"),
        ("#ff7f0e", "coarse goal g0"),
        ("#9467bd", "stage-1 goal"),
    ];
    for (i, (c, name)) in legend.iter().enumerate() {
        let x = 5.0 + (i % 4) as f64 * 128.0;
        let y = h + 12.0 + (i / 4) as f64 * 14.0;
        let _ = writeln!(
            s,
            "<rect x=\"{x}\" y=\"{:.1}\" width=\"10\" height=\"10\" fill=\"{c}\"/><text x=\"{}\" y=\"{y:.1}\">{name}</text>",
            y - 9.0,
            x + 14.0
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{:.0} m across</text>",
        w - 5.0,
        h + 36.0,
        f.span
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_has_band_and_bars() {
        let svg = residual_histogram(&[("base", "#777", &[1, 2, 3, 0, 5])], 5.0);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert!(svg.contains("20–35 m band"));
        assert!(svg.matches("<rect").count() >= 6);
    }
}
