//! The report assembly: sections of tables, figures and paragraphs, rendered as
//! `report.md` and a self-contained `report.html` (inline SVG, no scripts, no external URLs, so
//! it opens offline), `report.json` (the tables as data), `figures/*.{svg,png,pdf}` (PNG and PDF
//! rendered from the SVG by `crate::render`) and `timing.json`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;

use lguvi_core::source::write_atomic;

use crate::table::{self, Table, esc};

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
    /// `NAME.svg`; the PNG and PDF are `NAME.png` and `NAME.pdf` beside it.
    pub file: String,
    pub caption: String,
    /// The episode a top-down figure shows.
    pub episode: Option<String>,
    pub svg: String,
}

impl Figure {
    /// The file name of the figure in format `ext` (svg, png, pdf).
    pub fn file_as(&self, ext: &str) -> String {
        format!("{}.{ext}", self.file.trim_end_matches(".svg"))
    }
}

/// The report as Markdown: the title, the header lines, then each section.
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
            out.push_str(&table::markdown(t));
        }
        for f in &s.figures {
            let _ = writeln!(
                out,
                "![{}](figures/{})  \n[PNG](figures/{}) · [PDF](figures/{})\n",
                f.caption,
                f.file,
                f.file_as("png"),
                f.file_as("pdf")
            );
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

/// The report as one self-contained HTML page.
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
            out.push_str(&table::html(t));
        }
        for f in &s.figures {
            let _ = writeln!(
                out,
                "<figure id=\"fig-{}\">\n{}\n<figcaption>{} (<a href=\"figures/{}\">SVG</a> · <a href=\"figures/{}\">PNG</a> · <a href=\"figures/{}\">PDF</a>)</figcaption>\n</figure>",
                f.file.trim_end_matches(".svg"),
                f.svg,
                esc(&f.caption),
                esc(&f.file),
                esc(&f.file_as("png")),
                esc(&f.file_as("pdf"))
            );
        }
        out.push_str("</section>\n");
    }
    out.push_str("</body>\n</html>\n");
    out
}

pub const TITLE: &str = "RACO / LG-UVI reproduction";

/// Writes every figure to `OUT/figures/` (SVG, PNG, PDF) and the reports to `OUT/`; `meta` and
/// `header` go into report.json with the tables. Every PNG and PDF is rendered before the first
/// file is written, so a figure that cannot be rendered leaves nothing new behind. Returns how
/// many figures were written.
pub fn write(
    out: &Path,
    header: &[String],
    sections: &[Section],
    meta: serde_json::Value,
    data_hash: &str,
) -> anyhow::Result<usize> {
    let md = markdown(TITLE, header, sections);
    let page = html(TITLE, header, sections);
    let mut tables = BTreeMap::new();
    for t in sections.iter().flat_map(|s| s.tables.iter()) {
        tables.insert(t.id.clone(), t);
    }
    let mut figures = Vec::new();
    let mut files: Vec<(String, Vec<u8>)> = Vec::new();
    for f in sections.iter().flat_map(|s| s.figures.iter()) {
        for ext in ["svg", "png", "pdf"] {
            let name = f.file_as(ext);
            let bytes = crate::render::as_format(&f.svg, ext, &format!("figure {name}"))?;
            files.push((name, bytes));
        }
        let mut j = serde_json::json!({
            "file": format!("figures/{}", f.file),
            "png": format!("figures/{}", f.file_as("png")),
            "pdf": format!("figures/{}", f.file_as("pdf")),
            "caption": f.caption,
        });
        if let (Some(e), Some(o)) = (&f.episode, j.as_object_mut()) {
            o.insert("episode_id".into(), serde_json::json!(e));
        }
        figures.push(j);
    }
    for (name, bytes) in &files {
        let p = out.join("figures").join(name);
        write_atomic(&p, bytes).with_context(|| format!("cannot write {}", p.display()))?;
    }
    let json = serde_json::json!({
        "meta": meta,
        "header": header,
        "tables": tables,
        "figures": figures,
    });
    let json = crate::provenance::stamp(crate::provenance::provenance(Some(data_hash), &[]), &json);
    let mut jb = serde_json::to_vec_pretty(&json).context("serialising the report")?;
    jb.push(b'\n');
    for (name, bytes) in [
        ("report.md", md.as_bytes()),
        ("report.html", page.as_bytes()),
        ("report.json", jb.as_slice()),
    ] {
        let p = out.join(name);
        write_atomic(&p, bytes).with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(figures.len())
}
