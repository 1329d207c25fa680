//! Writing one figure to disk: the embedded font, `STEM.svg` + `STEM.png` through temporary
//! names published with [`crate::output::fs::publish`] (so a reader never sees half a figure and
//! `own.rs` recognises a killed run's partials), and plotters' errors said in words.

use super::{PlotError, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use super::{FONT, SIZE};

/// Register DejaVu Sans for the bitmap backend; the first call does it, later calls reuse the
/// outcome. Text layout needs it for the SVG too (legend boxes, label offsets).
fn ensure_font() -> Result<()> {
    // Whether it worked: the font error itself is not Clone, and its text is of no use.
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .and_then(|_| register_font(FONT, FontStyle::Bold, dejavu::sans::bold()))
            .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// `stem` + `suffix`, keeping any dots already in the stem's file name.
fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut s: OsString = stem.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

pub(super) fn plot_err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(readable_plot_error(&e.to_string()))
}

/// plotters' bitmap backend error displays as its Debug form (`ImageError(IoError(Os { code:
/// 28, kind: StorageFull, message: "No space left on device" }))`); say what the I/O error says
/// instead, with the kind, and leave any other message as it is.
fn readable_plot_error(text: &str) -> String {
    // The SVG backend wraps an I/O error twice ("backend error: Drawing backend error: File too
    // large (os error 27)"): say only the I/O error.
    if let Some((_, io)) = text.rsplit_once("Drawing backend error: ") {
        return format!("cannot write the file: {io}");
    }
    let quoted = |key: &str| {
        let start = text.find(key)? + key.len();
        let end = text[start..].find('"')?;
        Some(text[start..start + end].to_string())
    };
    let kind = text.find("kind: ").map(|i| {
        text[i + 6..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
    });
    match (quoted("message: \""), quoted("error: \""), kind) {
        (Some(m), _, Some(k)) | (None, Some(m), Some(k)) => format!("{m} ({k})"),
        (Some(m), _, None) | (None, Some(m), None) => m,
        (None, None, Some(k)) if text.contains("IoError(") || text.contains("IOError(") => {
            format!("I/O error ({k})")
        }
        _ => text.to_string(),
    }
}

/// Render `draw` to STEM.svg and STEM.png via temporary files and renames. The temporary names
/// keep the real extension because the bitmap backend picks its encoder from it.
pub(super) fn write_both<FS, FB>(stem: &Path, draw_svg: FS, draw_png: FB) -> Result<[PathBuf; 2]>
where
    FS: FnOnce(DrawingArea<SVGBackend, Shift>) -> Result<()>,
    FB: FnOnce(DrawingArea<BitMapBackend, Shift>) -> Result<()>,
{
    ensure_font()?;
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|err| PlotError::CreateDir {
            path: dir.to_path_buf(),
            err,
        })?;
    }
    let tag = format!(".partial-{}", std::process::id());
    let svg = with_suffix(stem, ".svg");
    let png = with_suffix(stem, ".png");
    let svg_tmp = with_suffix(stem, &format!("{tag}.svg"));
    let png_tmp = with_suffix(stem, &format!("{tag}.png"));
    let result = (|| -> Result<()> {
        let writing = |path: &Path| {
            let path = path.to_path_buf();
            move |err| PlotError::Writing {
                path,
                err: Box::new(err),
            }
        };
        let moving = |path: &Path| {
            let path = path.to_path_buf();
            move |err| PlotError::Publish { path, err }
        };
        draw_svg(SVGBackend::new(&svg_tmp, SIZE).into_drawing_area()).map_err(writing(&svg))?;
        crate::output::fs::crash_point();
        draw_png(BitMapBackend::new(&png_tmp, SIZE).into_drawing_area()).map_err(writing(&png))?;
        crate::output::fs::crash_point();
        crate::output::fs::publish(&svg_tmp, &svg).map_err(moving(&svg))?;
        crate::output::fs::crash_point();
        crate::output::fs::publish(&png_tmp, &png).map_err(moving(&png))?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&svg_tmp);
        let _ = std::fs::remove_file(&png_tmp);
    }
    result.map(|_| [svg, png])
}

#[cfg(test)]
mod tests {
    #[test]
    fn bitmap_io_errors_are_said_in_words_not_as_a_debug_dump() {
        let dump = r#"ImageError(IoError(Os { code: 28, kind: StorageFull, message: "No space left on device" }))"#;
        assert_eq!(
            super::readable_plot_error(dump),
            "No space left on device (StorageFull)"
        );
        let custom = r#"ImageError(IoError(Custom { kind: StorageFull, error: "write zero" }))"#;
        assert_eq!(
            super::readable_plot_error(custom),
            "write zero (StorageFull)"
        );
        assert_eq!(super::readable_plot_error("font missing"), "font missing");
        // The SVG backend's double wrapping (a full disk said "Drawing backend error").
        assert_eq!(
            super::readable_plot_error(
                "backend error: Drawing backend error: File too large (os error 27)"
            ),
            "cannot write the file: File too large (os error 27)"
        );
    }
}
