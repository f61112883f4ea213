//! The report assembly: sections of tables, figures and paragraphs, rendered as
//! `report.md` and a self-contained `report.html` (inline SVG, no scripts, no external URLs, so
//! it opens offline), `report.json` (the tables as data), `figures/*.svg` and `timing.json`.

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
    pub file: String,
    pub caption: String,
    pub svg: String,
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

pub const TITLE: &str = "RACO / LG-UVI reproduction";

/// Writes every figure to `OUT/figures/` and the reports to `OUT/`; `meta` and `header` go
/// into report.json with the tables. Returns how many figures were written.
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
    for f in sections.iter().flat_map(|s| s.figures.iter()) {
        let p = out.join("figures").join(&f.file);
        write_atomic(&p, f.svg.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        figures
            .push(serde_json::json!({"file": format!("figures/{}", f.file), "caption": f.caption}));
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
