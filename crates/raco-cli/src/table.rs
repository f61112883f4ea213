//! The one table model of the CLI and its three renderers: plain text (the stdout tables of
//! `score`, `compare` and `eval`), Markdown and HTML (the `reproduce` report, `reproduce/`).
//!
//! A [`Table`] is a title, a header, rows of cells (already formatted strings) and a note. The
//! plain-text layout (column widths, alignment, the gap before each column) travels with it
//! but is not part of what `report.json` serialises.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use lguvi_core::metrics::{ALL_METRICS, METRICS, Metric, shown};
use lguvi_core::score::ScoreFile;
use lguvi_core::stats::PairedDelta;

/// One table, as every renderer sees it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Table {
    /// Anchor id in the HTML and key in report.json (empty on stdout).
    pub id: String,
    pub title: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// One line under the table (what the numbers are, where they come from).
    pub note: String,
    /// Plain-text layout of the columns; a cell past the last column takes the last one's.
    #[serde(skip)]
    pub columns: Vec<Column>,
}

/// How a plain-text column is laid out: `gap` spaces before it, then the cell padded to
/// `width` (0: not padded).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Column {
    pub gap: usize,
    pub width: usize,
    pub align: Align,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Align {
    #[default]
    Left,
    Right,
}

impl Column {
    pub const fn left(gap: usize, width: usize) -> Column {
        Column {
            gap,
            width,
            align: Align::Left,
        }
    }

    pub const fn right(gap: usize, width: usize) -> Column {
        Column {
            gap,
            width,
            align: Align::Right,
        }
    }
}

impl Table {
    pub fn new(id: &str, title: &str, header: &[&str], note: &str) -> Table {
        Table {
            id: id.to_string(),
            title: title.to_string(),
            header: header.iter().map(|h| h.to_string()).collect(),
            note: note.to_string(),
            ..Table::default()
        }
    }

    /// A table for stdout: no id, no note, laid out by `columns`.
    pub fn text(title: &str, header: Vec<String>, columns: &[Column]) -> Table {
        Table {
            title: title.to_string(),
            header,
            columns: columns.to_vec(),
            ..Table::default()
        }
    }

    /// Appends a row; it has one cell per header column (a wider or narrower row is a bug in
    /// the table's code, caught by every test that renders it).
    pub fn push(&mut self, row: Vec<String>) {
        assert_eq!(
            row.len(),
            self.header.len(),
            "table `{}`: a row of {} cells under {} columns",
            self.id,
            row.len(),
            self.header.len()
        );
        self.rows.push(row);
    }
}

/// Plain text: the title line (when there is one), the header, the rows, the note (when there
/// is one).
pub fn text(t: &Table) -> String {
    let mut out = String::new();
    if !t.title.is_empty() {
        let _ = writeln!(out, "{}", t.title);
    }
    for cells in std::iter::once(&t.header).chain(&t.rows) {
        for (i, c) in cells.iter().enumerate() {
            let col = t.columns.get(i).or(t.columns.last()).copied();
            let col = col.unwrap_or_default();
            out.extend(std::iter::repeat_n(' ', col.gap));
            let w = col.width;
            let _ = match col.align {
                Align::Left => write!(out, "{c:<w$}"),
                Align::Right => write!(out, "{c:>w$}"),
            };
        }
        out.push('\n');
    }
    if !t.note.is_empty() {
        let _ = writeln!(out, "{}", t.note);
    }
    out
}

/// Markdown: a `###` heading, the pipe table (`|` in cells escaped), the note, a blank line.
pub fn markdown(t: &Table) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "### {}\n", t.title);
    let line = |out: &mut String, cells: &[String]| {
        let cells: Vec<String> = cells.iter().map(|s| s.replace('|', "\\|")).collect();
        let _ = writeln!(out, "| {} |", cells.join(" | "));
    };
    line(&mut out, &t.header);
    let _ = writeln!(out, "|{}", "---|".repeat(t.header.len()));
    for r in &t.rows {
        line(&mut out, r);
    }
    if !t.note.is_empty() {
        let _ = writeln!(out, "\n{}", t.note);
    }
    out.push('\n');
    out
}

/// HTML: an `<h3>` with the table's id, the `<table>` (cells escaped), the note as
/// `<p class="note">`.
pub fn html(t: &Table) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "<h3 id=\"{}\">{}</h3>", t.id, esc(&t.title));
    let _ = writeln!(out, "<table>\n<thead><tr>");
    for h in &t.header {
        let _ = write!(out, "<th>{}</th>", esc(h));
    }
    let _ = writeln!(out, "</tr></thead>\n<tbody>");
    for r in &t.rows {
        out.push_str("<tr>");
        for c in r {
            let _ = write!(out, "<td>{}</td>", esc(c));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody>\n</table>\n");
    if !t.note.is_empty() {
        let _ = writeln!(out, "<p class=\"note\">{}</p>", esc(&t.note));
    }
    out
}

/// HTML (and SVG) text escaping.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A metric column's header: `NE (m)`, `SR (%)` (a name outside the vocabulary as a rate).
fn label(metric: &str) -> String {
    Metric::by_name(metric).map_or_else(|| format!("{metric} (%)"), Metric::label)
}

/// `score`'s stdout: what was scored, each metric with its 95% interval, the means by type.
pub fn score_table(f: &ScoreFile) -> String {
    let m = &f.meta;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "LG-UVI score: split {}, profile {}, method {}, association {}",
        m.split,
        m.profile.as_str(),
        m.method,
        m.association.as_str()
    );
    let _ = writeln!(
        out,
        "episodes evaluated {} (records read {}, marker-filtered {}, bad records skipped {}, without trajectory {})",
        m.episodes_evaluated,
        m.records_read,
        m.marker_filtered,
        m.bad_records_skipped,
        m.missing_trajectories
    );
    // The interval column is not padded, but its header is (as it always was).
    let header = vec!["metric".into(), "value".into(), format!("{:<18}", "95% CI")];
    let columns = [Column::left(0, 12), Column::right(1, 8), Column::left(2, 0)];
    let mut t = Table::text("", header, &columns);
    for m in ALL_METRICS {
        if let Some(s) = f.aggregate.get(m.name) {
            t.push(vec![
                m.label(),
                format!("{:.2}", m.shown(s.mean)),
                format!("[{:.2}, {:.2}]", m.shown(s.ci95[0]), m.shown(s.ci95[1])),
            ]);
        }
    }
    out.push_str(&text(&t));
    let cols: Vec<&str> = METRICS
        .iter()
        .copied()
        .filter(|c| f.aggregate.contains_key(*c))
        .collect();
    let mut header = vec!["type".to_string(), "episodes".to_string()];
    header.extend(cols.iter().map(|c| c.to_string()));
    let columns = [Column::left(0, 10), Column::right(1, 8)];
    let mut t = Table::text("", header, &columns);
    for (ty, b) in &f.per_type {
        let mut row = vec![ty.to_string(), b.episodes.to_string()];
        row.extend(cols.iter().map(|c| {
            let v = b.means.get(*c).copied().unwrap_or(f64::NAN);
            format!("{:.2}", shown(c, v))
        }));
        t.push(row);
    }
    out.push('\n');
    out.push_str(&text(&t));
    out
}

/// `compare`'s stdout (and eval's comparisons with the base): B − A per metric, paired.
pub fn compare_table(a: &str, b: &str, n: usize, rows: &BTreeMap<String, PairedDelta>) -> String {
    let maps = rows.values().next().map_or(0, |r| r.maps);
    let title = format!(
        "paired comparison on {n} episodes of {maps} maps: B = {b} vs A = {a} (delta = B - A; maps: resampled by map)"
    );
    let header = [
        "metric",
        "A",
        "B",
        "delta",
        "95% CI (paired)",
        "95% CI (maps)",
        "A only",
        "B only",
        "McNemar p",
    ];
    let columns = [
        Column::left(0, 12),
        Column::right(1, 8),
        Column::right(1, 8),
        Column::right(1, 8),
        Column::left(2, 20),
        Column::left(2, 20),
        Column::right(1, 7),
        Column::right(1, 7),
        Column::right(1, 10),
    ];
    let header = header.iter().map(|h| h.to_string()).collect();
    let mut t = Table::text(&title, header, &columns);
    let opt = |v: Option<usize>| v.map(|x| x.to_string()).unwrap_or_else(|| "-".into());
    for m in ALL_METRICS {
        if let Some(r) = rows.get(m.name) {
            t.push(vec![
                m.label(),
                format!("{:.2}", m.shown(r.a)),
                format!("{:.2}", m.shown(r.b)),
                format!("{:+.2}", m.shown(r.delta)),
                format!("[{:+.2}, {:+.2}]", m.shown(r.ci95[0]), m.shown(r.ci95[1])),
                format!(
                    "[{:+.2}, {:+.2}]",
                    m.shown(r.ci95_maps[0]),
                    m.shown(r.ci95_maps[1])
                ),
                opt(r.a_only),
                opt(r.b_only),
                r.mcnemar_p
                    .map(|p| format!("{p:.4}"))
                    .unwrap_or_else(|| "-".into()),
            ]);
        }
    }
    text(&t)
}

/// `eval`'s main tables: one row per method, the mean of each metric in `cols`.
pub fn main_table(title: &str, rows: &[(String, &ScoreFile)], cols: &[&str]) -> String {
    let mut header = vec!["method".to_string()];
    header.extend(cols.iter().map(|c| label(c)));
    let mut t = Table::text(title, header, &[Column::left(0, 34), Column::right(1, 11)]);
    for (name, f) in rows {
        let mut row = vec![name.clone()];
        row.extend(cols.iter().map(|c| {
            let v = f.aggregate.get(*c).map_or(f64::NAN, |s| s.mean);
            format!("{:.2}", shown(c, v))
        }));
        t.push(row);
    }
    text(&t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_and_html_escape_cells() {
        let mut t = Table::new("t", "T", &["a", "b|c"], "");
        t.push(vec!["<x>".into(), "1".into()]);
        assert!(markdown(&t).contains("b\\|c"));
        assert!(html(&t).contains("&lt;x&gt;"));
    }

    #[test]
    fn text_pads_by_column_and_repeats_the_last_layout() {
        let mut t = Table::text(
            "title",
            vec!["a".into(), "b".into(), "c".into()],
            &[Column::left(0, 3), Column::right(2, 4)],
        );
        t.push(vec!["x".into(), "1".into(), "22".into()]);
        assert_eq!(text(&t), "title\na       b     c\nx       1    22\n");
    }
}
