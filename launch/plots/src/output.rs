//! Writing a figure: drawn once into a PNG and once into an SVG, each under a temporary name in
//! the output directory and renamed into place, so an interrupted run never leaves a file that
//! looks complete (a rename within a directory is atomic).

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::primitives::PlotResult;
use super::style::{HEIGHT_PX, WIDTH_PX};

/// Something drawn into a whole figure, on any backend (it is drawn twice: PNG and SVG).
pub(crate) trait Draw {
    /// Draws the figure onto `root`, the whole canvas.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Makes the temporary names unique within this process (the pid, across processes).
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A temporary name for `dir/NAME.EXT`: hidden, and marked `.tmp-` so a stray one is
/// recognisable.
fn tmp_path(dir: &Path, name: &str, ext: &str) -> PathBuf {
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    // The bitmap encoder picks the format from the extension, so keep it last.
    dir.join(format!(".{name}.tmp-{}-{n}.{ext}", std::process::id()))
}

/// Renders `fig` to `out_dir/NAME.png` and `out_dir/NAME.svg` (WIDTH_PX x HEIGHT_PX) via
/// temporary files, and returns the two paths. On an error neither temporary file is left.
pub(crate) fn write_figure(out_dir: &Path, name: &str, fig: &impl Draw) -> Result<Vec<PathBuf>> {
    let png = out_dir.join(format!("{name}.png"));
    let svg = out_dir.join(format!("{name}.svg"));

    let tmp = tmp_path(out_dir, name, "png");
    let res = (|| {
        let root = BitMapBackend::new(&tmp, (WIDTH_PX, HEIGHT_PX)).into_drawing_area();
        fig.draw(&root)?;
        root.present().plot("encoding PNG")
    })();
    // The backend is dropped by now: on an error it may still have written the temporary file
    // (plotters presents on drop), so remove it after, not before.
    let res = res.and_then(|()| {
        fs::rename(&tmp, &png).with_context(|| format!("cannot move PNG into {}", png.display()))
    });
    if let Err(e) = res {
        let _ = fs::remove_file(&tmp);
        return Err(e.context(format!("rendering {}", png.display())));
    }

    // The SVG is drawn into memory, so only its write can leave a partial file.
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (WIDTH_PX, HEIGHT_PX)).into_drawing_area();
        fig.draw(&root)
            .and_then(|()| root.present().plot("finishing SVG"))
            .with_context(|| format!("rendering {}", svg.display()))?;
    }
    let tmp = tmp_path(out_dir, name, "svg");
    let res = fs::write(&tmp, text.as_bytes())
        .with_context(|| format!("cannot write {}", tmp.display()))
        .and_then(|()| {
            fs::rename(&tmp, &svg)
                .with_context(|| format!("cannot move SVG into {}", svg.display()))
        });
    if let Err(e) = res {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(vec![png, svg])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_run::TempDir;
    use anyhow::bail;

    /// A figure that fills the canvas, then fails if `fail`.
    struct Fill {
        fail: bool,
    }

    impl Draw for Fill {
        fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
            root.fill(&RED).plot("filling")?;
            if self.fail {
                bail!("drawing failed on purpose");
            }
            Ok(())
        }
    }

    fn names_in(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_figure_is_written_as_png_and_svg_and_nothing_else_is_left() {
        let tmp = TempDir::new("output");
        let written = write_figure(&tmp.0, "fill", &Fill { fail: false }).unwrap();
        assert_eq!(
            written,
            vec![tmp.0.join("fill.png"), tmp.0.join("fill.svg")]
        );
        assert_eq!(names_in(&tmp.0), ["fill.png", "fill.svg"]);
        let png = fs::read(tmp.0.join("fill.png")).unwrap();
        assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"));
        let svg = fs::read_to_string(tmp.0.join("fill.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains(&format!("width=\"{WIDTH_PX}\"")));
    }

    #[test]
    fn a_failed_figure_is_an_error_naming_its_file_and_leaves_no_file() {
        let tmp = TempDir::new("outputfail");
        let err = write_figure(&tmp.0, "broken", &Fill { fail: true }).unwrap_err();
        let err = format!("{err:#}");
        assert!(
            err.contains("broken.png") && err.contains("on purpose"),
            "{err}"
        );
        assert!(names_in(&tmp.0).is_empty(), "{:?}", names_in(&tmp.0));
        // A directory that does not exist cannot take the figure.
        let gone = tmp.0.join("missing");
        let err = format!(
            "{:#}",
            write_figure(&gone, "fill", &Fill { fail: false }).unwrap_err()
        );
        assert!(err.contains("fill.png"), "{err}");
    }
}
