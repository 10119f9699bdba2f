//! The TrueType font every chart's text is drawn with (plotters' `ab_glyph`
//! backend needs no system font libraries, only a font file). DejaVu Sans
//! ships with the machine image (Debian's `fonts-dejavu-core`, which
//! `.ci/run` makes sure of); without it no chart is drawn and the caller is
//! told why.
//!
//! It only finds and registers the font, once per process, and must not draw:
//! every chart calls `register` before its text (the experiment's plots, the
//! snapshot, the learning curve).

use std::sync::OnceLock;

use plotters::style::FontStyle;

/// The family name charts ask for (registered by [`register`]).
pub const FONT: &str = "sans-serif";

/// Where the font is looked for.
pub const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers the font as `sans-serif`, once per process.
pub fn register() -> Result<(), String> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let bytes = FONT_PATHS
            .iter()
            .find_map(|p| std::fs::read(p).ok())
            .ok_or_else(|| format!("no font found (looked for {})", FONT_PATHS.join(", ")))?;
        // plotters keeps a 'static reference to the font's bytes.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| "the font file is not a usable TrueType font".to_string())
    })
    .clone()
}
