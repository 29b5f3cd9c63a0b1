//! Drawing primitives shared by the run figures and the benchmark latency CDFs
//! (`crate::bench`): decimation of long series, data extents and axis ranges, tick and number
//! formatting, markers and curves, legends, and the figure frame and chart builders.

mod chart;
mod decimate;
mod extent;
mod format;
mod legend;
mod marks;

pub(crate) use chart::{
    chart_builder, draw_time_panels, equal_aspect_chart, frame, mesh, span_of, Panel,
};
pub(crate) use decimate::{decimate_minmax, decimate_path, MAX_POINTS};
pub(crate) use extent::{log_range, Bounds, Extent, LOG_FLOOR};
pub(crate) use format::{fmt_num, fmt_tick};
pub(crate) use legend::{draw_legend, Glyph, LegendItem};
pub(crate) use marks::{draw_curve, draw_marker, Curve, Shape};

use std::fmt::Display;

use anyhow::{anyhow, Result};

/// Converts plotters' errors into anyhow errors saying what was being drawn. Plotters' error
/// type is generic over the backend (and not `Send + Sync` for every backend), so `?` with
/// `.context` does not apply to it directly.
pub(crate) trait PlotResult<T> {
    /// The result, its error (if any) prefixed with `what`.
    fn plot(self, what: &str) -> Result<T>;
}

impl<T, E: Display> PlotResult<T> for std::result::Result<T, E> {
    fn plot(self, what: &str) -> Result<T> {
        self.map_err(|e| anyhow!("{what}: {e}"))
    }
}
