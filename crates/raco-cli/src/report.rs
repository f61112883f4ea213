//! The `reproduce` report: one table model rendered as Markdown and as self-contained HTML,
//! and the figures as inline SVG (no scripts, no external URLs, so it opens offline).

use std::fmt::Write as _;

use serde::Serialize;

/// One table of the report, as both renderers see it.
#[derive(Debug, Clone, Serialize)]
pub struct Table {
    /// Anchor id in the HTML and key in report.json.
    pub id: String,
    pub title: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// One line under the table (what the numbers are, where they come from).
    pub note: String,
}

impl Table {
    pub fn new(id: &str, title: &str, header: &[&str], note: &str) -> Table {
        Table {
            id: id.to_string(),
            title: title.to_string(),
            header: header.iter().map(|h| h.to_string()).collect(),
            rows: Vec::new(),
            note: note.to_string(),
        }
    }

    pub fn push(&mut self, row: Vec<String>) {
        self.rows.push(row);
    }

    pub fn markdown(&self) -> String {
        let mut out = String::new();
        let cell = |s: &str| s.replace('|', "\\|");
        let _ = writeln!(
            out,
            "| {} |",
            self.header
                .iter()
                .map(|h| cell(h))
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(out, "|{}", "---|".repeat(self.header.len()));
        for r in &self.rows {
            let _ = writeln!(
                out,
                "| {} |",
                r.iter().map(|c| cell(c)).collect::<Vec<_>>().join(" | ")
            );
        }
        out
    }

    fn html(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "<table>\n<thead><tr>");
        for h in &self.header {
            let _ = write!(out, "<th>{}</th>", esc(h));
        }
        let _ = writeln!(out, "</tr></thead>\n<tbody>");
        for r in &self.rows {
            out.push_str("<tr>");
            for c in r {
                let _ = write!(out, "<td>{}</td>", esc(c));
            }
            out.push_str("</tr>\n");
        }
        out.push_str("</tbody>\n</table>\n");
        out
    }
}

/// A section of the report: tables, figures (file name + SVG text) and paragraphs.
#[derive(Debug, Clone, Default)]
pub struct Section {
    pub id: String,
    pub title: String,
    pub text: Vec<String>,
    pub tables: Vec<Table>,
    pub figures: Vec<Figure>,
}

#[derive(Debug, Clone)]
pub struct Figure {
    pub file: String,
    pub caption: String,
    pub svg: String,
}

pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

pub fn markdown(title: &str, header: &[String], sections: &[Section]) -> String {
    let mut out = format!("# {title}\n\n");
    for l in header {
        let _ = writeln!(out, "{l}  ");
    }
    for s in sections {
        let _ = writeln!(out, "\n## {}\n", s.title);
        for t in &s.text {
            let _ = writeln!(out, "{t}\n");
        }
        for t in &s.tables {
            let _ = writeln!(out, "### {}\n", t.title);
            out.push_str(&t.markdown());
            if !t.note.is_empty() {
                let _ = writeln!(out, "\n{}", t.note);
            }
            out.push('\n');
        }
        for f in &s.figures {
            let _ = writeln!(out, "![{}](figures/{})\n", f.caption, f.file);
        }
    }
    out
}

const CSS: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2em auto;max-width:1200px;color:#222;padding:0 1em}\
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}h3{font-size:1.05em}\
table{border-collapse:collapse;margin:.5em 0 .3em;font-size:.85em}th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right}td{white-space:nowrap}\
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}p.note{font-size:.85em;color:#555;margin-top:.2em}\
figure{margin:1em 0;display:inline-block;vertical-align:top}figcaption{font-size:.85em;color:#444;max-width:560px}\
nav a{margin-right:1em}.meta{font-size:.9em;color:#444}";

pub fn html(title: &str, header: &[String], sections: &[Section]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>{}</h1>",
        esc(title),
        esc(title)
    );
    out.push_str("<div class=\"meta\">\n");
    for l in header {
        let _ = writeln!(out, "<p>{}</p>", esc(l));
    }
    out.push_str("</div>\n<nav>");
    for s in sections {
        let _ = write!(out, "<a href=\"#{}\">{}</a>", s.id, esc(&s.title));
    }
    out.push_str("</nav>\n");
    for s in sections {
        let _ = writeln!(out, "<section id=\"{}\">\n<h2>{}</h2>", s.id, esc(&s.title));
        for t in &s.text {
            let _ = writeln!(out, "<p>{}</p>", esc(t));
        }
        for t in &s.tables {
            let _ = writeln!(out, "<h3 id=\"{}\">{}</h3>", t.id, esc(&t.title));
            out.push_str(&t.html());
            if !t.note.is_empty() {
                let _ = writeln!(out, "<p class=\"note\">{}</p>", esc(&t.note));
            }
        }
        for f in &s.figures {
            let _ = writeln!(
                out,
                "<figure id=\"fig-{}\">\n{}\n<figcaption>{}</figcaption>\n</figure>",
                f.file.trim_end_matches(".svg"),
                f.svg,
                esc(&f.caption)
            );
        }
        out.push_str("</section>\n");
    }
    out.push_str("</body>\n</html>\n");
    out
}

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

/// Everything one top-down panel of Fig. 3 draws, in world metres.
pub struct Panel<'a> {
    pub title: String,
    pub subtitle: String,
    /// (footprint polygon or box corners, is_target, is_hard_distractor, is_anchor)
    pub objects: Vec<(Vec<[f64; 2]>, bool, bool, bool)>,
    pub target_xy: [f64; 2],
    /// Zone: a circle (centre, radius) or rings (contour buffer).
    pub zone_circle: Option<([f64; 2], f64)>,
    pub zone_rings: Vec<Vec<[f64; 2]>>,
    pub base: &'a [[f64; 3]],
    pub raco: &'a [[f64; 3]],
    pub g0: [f64; 2],
    pub stage1_goal: [f64; 2],
}

pub fn panel_svg(p: &Panel<'_>) -> String {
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
    let (ox, oy) = (cx - span / 2.0, cy - span / 2.0);
    let top = 34.0;
    let k = (w - 10.0) / span;
    let sx = |x: f64| 5.0 + (x - ox) * k;
    let sy = |y: f64| top + (h - top - 5.0) - (y - oy) * k * (h - top - 5.0) / (w - 10.0);
    let inside = |q: &[f64; 2]| q[0] >= ox && q[0] <= ox + span && q[1] >= oy && q[1] <= oy + span;
    let poly = |ring: &[[f64; 2]]| {
        ring.iter()
            .map(|q| format!("{:.1},{:.1}", sx(q[0]), sy(q[1])))
            .collect::<Vec<_>>()
            .join(" ")
    };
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
    for (ring, target, hard, anchor) in &p.objects {
        if !ring.iter().any(inside) {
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
            poly(ring)
        );
    }
    if let Some((c, r)) = p.zone_circle {
        let _ = writeln!(
            s,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{:.1}\" fill=\"none\" stroke=\"#2ca02c\" stroke-dasharray=\"4 3\" stroke-width=\"1.5\"/>",
            sx(c[0]),
            sy(c[1]),
            r * k
        );
    }
    for ring in &p.zone_rings {
        let _ = writeln!(
            s,
            "<polygon points=\"{}\" fill=\"none\" stroke=\"#2ca02c\" stroke-dasharray=\"4 3\" stroke-width=\"1.5\"/>",
            poly(ring)
        );
    }
    for (traj, color, width, dash) in [
        (p.base, "#7f7f7f", 4.0, " stroke-dasharray=\"6 3\""),
        (p.raco, "#d62728", 1.8, ""),
    ] {
        let line = traj
            .iter()
            .map(|q| format!("{:.1},{:.1}", sx(q[0]), sy(q[1])))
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
                sx(e[0]),
                sy(e[1])
            );
        }
    }
    let cross = |s: &mut String, q: [f64; 2], color: &str| {
        let (x, y) = (sx(q[0]), sy(q[1]));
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
            sx(q[0]) - 4.0,
            sy(q[1]) - 4.0,
            sx(q[0]) + 6.0,
            sy(q[1]) - 6.0
        );
    }
    cross(&mut s, p.g0, "#ff7f0e");
    cross(&mut s, p.stage1_goal, "#9467bd");
    let _ = writeln!(
        s,
        "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"5\" fill=\"none\" stroke=\"#145214\" stroke-width=\"2\"/>",
        sx(p.target_xy[0]),
        sy(p.target_xy[1])
    );
    s.push_str("</g>\n");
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
        span
    );
    s.push_str("</svg>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_and_html_escape_cells() {
        let mut t = Table::new("t", "T", &["a", "b|c"], "");
        t.push(vec!["<x>".into(), "1".into()]);
        assert!(t.markdown().contains("b\\|c"));
        assert!(t.html().contains("&lt;x&gt;"));
    }

    #[test]
    fn histogram_has_band_and_bars() {
        let svg = residual_histogram(&[("base", "#777", &[1, 2, 3, 0, 5])], 5.0);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert!(svg.contains("20–35 m band"));
        assert!(svg.matches("<rect").count() >= 6);
    }
}
