//! PNG copies of the report's SVG figures, rasterised with resvg (pure Rust) and the system's
//! fonts. Separate from [`super::plots`] so the figures stay vector-first: the SVG is the
//! figure, the PNG a convenience for viewers that cannot show SVG. Without any usable font the
//! copies are skipped with a reason (text would be missing), never drawn half-empty.

use resvg::{tiny_skia, usvg};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use thiserror::Error;

/// Sans-serif families tried in order for the plots' `sans-serif` text.
const SANS: [&str; 4] = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "Arial"];

/// A PNG copy could not be made.
#[derive(Debug, Error)]
pub enum PngError {
    /// No font on this machine (`scripts/bootstrap` installs DejaVu on Debian).
    #[error("no system font found: PNG copies skipped (install fonts-dejavu-core)")]
    NoFonts,
    #[error("{path}: {reason}")]
    Convert { path: PathBuf, reason: String },
}

/// Rasterises SVG files to PNG beside them, sharing one font database.
pub struct Rasteriser {
    options: usvg::Options<'static>,
    scale: f32,
}

impl Rasteriser {
    /// Loads the system fonts once; `scale` is pixels per SVG unit (2 gives a sharp figure).
    pub fn new(scale: f32) -> Result<Self, PngError> {
        let mut db = usvg::fontdb::Database::new();
        db.load_system_fonts();
        let sans = SANS
            .iter()
            .find(|f| {
                db.faces()
                    .any(|face| face.families.iter().any(|(n, _)| n == *f))
            })
            .map(|f| f.to_string())
            .or_else(|| {
                db.faces()
                    .next()
                    .and_then(|face| face.families.first().map(|(n, _)| n.clone()))
            })
            .ok_or(PngError::NoFonts)?;
        db.set_sans_serif_family(&sans);
        let options = usvg::Options {
            font_family: sans,
            fontdb: Arc::new(db),
            ..usvg::Options::default()
        };
        Ok(Rasteriser { options, scale })
    }

    /// Writes `svg` with the extension `png`; returns the PNG's path.
    pub fn convert(&self, svg: &Path) -> Result<PathBuf, PngError> {
        let err = |reason: String| PngError::Convert {
            path: svg.to_path_buf(),
            reason,
        };
        let data = std::fs::read(svg).map_err(|e| err(e.to_string()))?;
        let tree = usvg::Tree::from_data(&data, &self.options).map_err(|e| err(e.to_string()))?;
        let size = tree
            .size()
            .to_int_size()
            .scale_by(self.scale)
            .ok_or_else(|| err("empty figure".into()))?;
        let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height()).ok_or_else(|| {
            err(format!(
                "cannot allocate {}x{}",
                size.width(),
                size.height()
            ))
        })?;
        pixmap.fill(tiny_skia::Color::WHITE);
        resvg::render(
            &tree,
            tiny_skia::Transform::from_scale(self.scale, self.scale),
            &mut pixmap.as_mut(),
        );
        let png = svg.with_extension("png");
        pixmap.save_png(&png).map_err(|e| err(e.to_string()))?;
        Ok(png)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_svg_with_text_becomes_a_png_of_the_scaled_size() {
        let r = Rasteriser::new(2.0).expect("a system font (scripts/install-test-deps)");
        let dir = tempfile::tempdir().unwrap();
        let svg = dir.path().join("f.svg");
        std::fs::write(
            &svg,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="40" height="20"><text x="2" y="15" font-family="sans-serif" font-size="12">AoI</text></svg>"#,
        )
        .unwrap();
        let png = r.convert(&svg).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
        assert_eq!((w, h), (80, 40));
        // The text was drawn: some pixel is not white.
        let pix = tiny_skia::Pixmap::load_png(&png).unwrap();
        assert!(pix.pixels().iter().any(|p| p.red() < 128));
    }

    #[test]
    fn a_corrupt_svg_is_an_error_naming_the_file() {
        let r = Rasteriser::new(1.0).expect("a system font (scripts/install-test-deps)");
        let dir = tempfile::tempdir().unwrap();
        let svg = dir.path().join("bad.svg");
        std::fs::write(&svg, "<svg").unwrap();
        let e = r.convert(&svg).unwrap_err().to_string();
        assert!(e.contains("bad.svg"), "{e}");
    }
}
