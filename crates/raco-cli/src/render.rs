//! The figures' SVG text as PNG (resvg) and PDF (svg2pdf), from one usvg tree per figure.
//!
//! Text is laid out with the system fonts (fontdb): the figures name `DejaVu Sans, Liberation
//! Sans, Arial, Helvetica, sans-serif`, and the generic `sans-serif` (and usvg's default family)
//! is set to the first of [`FALLBACK`] that is installed, else to the first family found. So the
//! PNG and PDF bytes are deterministic on one machine but depend on its fonts; the SVG is the
//! pinned artefact (tests/golden_bytes.rs). svg2pdf writes no date into the PDF.

use std::sync::{Arc, OnceLock};

use anyhow::{Context, bail};
use resvg::usvg::{self, fontdb};

/// PNG resolution: 300 dots per inch (print quality at the figure's physical size).
pub const PNG_DPI: f32 = 300.0;

/// The families tried, in order, for `sans-serif` and for text whose family is not installed.
pub const FALLBACK: [&str; 6] = [
    "DejaVu Sans",
    "Liberation Sans",
    "Arial",
    "Helvetica",
    "Noto Sans",
    "FreeSans",
];

/// The system fonts, loaded once, and the family used for `sans-serif` (`None`: no font at all).
fn fonts() -> &'static (Arc<fontdb::Database>, Option<String>) {
    static DB: OnceLock<(Arc<fontdb::Database>, Option<String>)> = OnceLock::new();
    DB.get_or_init(|| {
        let mut db = fontdb::Database::new();
        db.load_system_fonts();
        let installed = |name: &str| {
            db.faces()
                .any(|f| f.families.iter().any(|(n, _)| n.eq_ignore_ascii_case(name)))
        };
        let family = FALLBACK
            .iter()
            .find(|n| installed(n))
            .map(|n| (*n).to_string())
            .or_else(|| {
                let mut names: Vec<String> = db
                    .faces()
                    .filter_map(|f| f.families.first().map(|(n, _)| n.clone()))
                    .collect();
                names.sort();
                names.into_iter().next()
            });
        if let Some(f) = &family {
            db.set_sans_serif_family(f.clone());
        }
        (Arc::new(db), family)
    })
}

/// The usvg tree of one figure; `name` names it in errors.
fn tree(svg: &str, name: &str) -> anyhow::Result<usvg::Tree> {
    let (db, family) = fonts();
    if family.is_none() {
        bail!(
            "{name}: no system font found (fontdb searched the usual font folders): PNG and PDF need one for the text; install e.g. fonts-dejavu-core"
        );
    }
    let opt = usvg::Options {
        fontdb: db.clone(),
        font_family: family.clone().unwrap_or_default(),
        ..usvg::Options::default()
    };
    usvg::Tree::from_str(svg, &opt).with_context(|| format!("{name}: the SVG does not parse"))
}

/// The figure as a PNG at [`PNG_DPI`] (the SVG's size in pt/in sets the physical size).
pub fn png(svg: &str, name: &str) -> anyhow::Result<Vec<u8>> {
    let t = tree(svg, name)?;
    // usvg sizes the tree in CSS pixels, 96 a inch.
    let zoom = PNG_DPI / 96.0;
    let size = t.size();
    let (w, h) = (
        (size.width() * zoom).ceil() as u32,
        (size.height() * zoom).ceil() as u32,
    );
    let mut pixmap = resvg::tiny_skia::Pixmap::new(w, h)
        .with_context(|| format!("{name}: empty figure ({w}×{h} px)"))?;
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(
        &t,
        resvg::tiny_skia::Transform::from_scale(zoom, zoom),
        &mut pixmap.as_mut(),
    );
    pixmap
        .encode_png()
        .with_context(|| format!("{name}: PNG encoding failed"))
}

/// The figure as a one-page PDF of the SVG's physical size, text as (subset) embedded fonts.
pub fn pdf(svg: &str, name: &str) -> anyhow::Result<Vec<u8>> {
    let t = tree(svg, name)?;
    // 96 CSS pixels an inch: a 252 pt wide SVG is a 252 pt wide page.
    let page = svg2pdf::PageOptions { dpi: 96.0 };
    svg2pdf::to_pdf(&t, svg2pdf::ConversionOptions::default(), page)
        .map_err(|e| anyhow::anyhow!("{name}: PDF conversion failed: {e}"))
}

/// The bytes of `svg` in the format `ext` names (`svg`, `png` or `pdf`).
pub fn as_format(svg: &str, ext: &str, name: &str) -> anyhow::Result<Vec<u8>> {
    match ext {
        "svg" => Ok(svg.as_bytes().to_vec()),
        "png" => png(svg, name),
        "pdf" => pdf(svg, name),
        other => bail!("{name}: unknown figure format `{other}` (svg, png or pdf)"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SVG: &str = "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"72pt\" height=\"36pt\" viewBox=\"0 0 72 36\"><rect x=\"0\" y=\"0\" width=\"36\" height=\"36\" fill=\"#d62728\"/><text x=\"40\" y=\"20\" font-size=\"8\" font-family=\"sans-serif\">Ab</text></svg>";

    #[test]
    fn png_and_pdf_are_written_at_the_physical_size() {
        if fonts().1.is_none() {
            eprintln!("skipped: no system font");
            return;
        }
        let p = png(SVG, "t").expect("png");
        assert!(p.starts_with(b"\x89PNG\r\n\x1a\n"));
        // IHDR: width and height, big-endian, at 300 dpi: 1 in × 0.5 in.
        assert_eq!(u32::from_be_bytes([p[16], p[17], p[18], p[19]]), 300);
        assert_eq!(u32::from_be_bytes([p[20], p[21], p[22], p[23]]), 150);
        let d = pdf(SVG, "t").expect("pdf");
        let text = String::from_utf8_lossy(&d);
        assert!(text.starts_with("%PDF-"));
        assert!(text.contains("/MediaBox [0 0 72 36]"), "{text}");
        assert!(!text.contains("CreationDate"));
        assert_eq!(
            pdf(SVG, "t").expect("pdf"),
            d,
            "PDF bytes are deterministic"
        );
        assert!(as_format(SVG, "jpg", "t").is_err());
    }
}
