//! The look shared by every figure: the canvas and legend sizes, the bundled font (registered
//! with plotters once), text sizes, the vehicle palette and other colours, and the marker,
//! colour and label of each kind of fault/recovery event.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

use anyhow::{bail, Result};
use plotters::style::{FontStyle, RGBColor};
use shoal_core::event::{Event, EventKind};

use super::primitives::Shape;

/// Width of every figure, pixels.
pub(crate) const WIDTH_PX: u32 = 1200;
/// Height of every figure, pixels.
pub(crate) const HEIGHT_PX: u32 = 800;
/// Width of the legend column on the right of every figure, pixels.
pub(crate) const LEGEND_WIDTH_PX: u32 = 250;
/// Font family name the bundled font is registered under (plotters' default family, so text
/// drawn without naming a family finds it too).
pub(crate) const FONT: &str = "sans-serif";
/// Text sizes, pixels.
pub(crate) const TITLE_SIZE_PX: u32 = 26;
pub(crate) const TICK_SIZE_PX: u32 = 15;
pub(crate) const DESC_SIZE_PX: u32 = 18;
pub(crate) const LEGEND_SIZE_PX: u32 = 15;

/// DejaVu Sans is compiled in so rendering needs no system fonts (CI machines and minimal
/// containers have none).
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static FONT_INIT: Once = Once::new();
static FONT_OK: AtomicBool = AtomicBool::new(false);

/// Registers the bundled font with plotters exactly once (plotters keeps a process-wide
/// registry; registering per figure would parse the font again each time).
pub(crate) fn ensure_font() -> Result<()> {
    FONT_INIT.call_once(|| {
        let ok = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok();
        FONT_OK.store(ok, Ordering::SeqCst);
    });
    if FONT_OK.load(Ordering::SeqCst) {
        Ok(())
    } else {
        bail!("the bundled font assets/DejaVuSans.ttf could not be parsed")
    }
}

/// Vehicle colours (matplotlib's tab10), indexed by the vehicle's rank in id order.
pub(crate) const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
pub(crate) const GRID_LIGHT: RGBColor = RGBColor(242, 242, 242);
pub(crate) const GRID_BOLD: RGBColor = RGBColor(215, 215, 215);
pub(crate) const OUTLINE_GREY: RGBColor = RGBColor(150, 150, 150);
pub(crate) const LIMIT_RED: RGBColor = RGBColor(200, 30, 30);

/// The colour of the vehicle (or series) of rank `rank`; the palette repeats past ten.
pub(crate) fn vehicle_color(rank: usize) -> RGBColor {
    PALETTE[rank % PALETTE.len()]
}

/// How an event is drawn: its marker, colour and legend label.
pub(crate) struct EventStyle {
    pub(crate) shape: Shape,
    pub(crate) color: RGBColor,
    pub(crate) label: String,
}

/// The style of an event. The kinds a reader looks for in a fault run (injection, detection,
/// reconfiguration, rejoin, restart, safe mode) each have their own; the rest share a grey
/// triangle labelled with the kind's name.
pub(crate) fn event_style(event: &Event) -> EventStyle {
    let (shape, color, label) = match event.kind {
        EventKind::FaultInjected { .. } => (Shape::Cross, RGBColor(200, 0, 0), "fault injected"),
        EventKind::FaultDetected { .. } => {
            (Shape::Diamond, RGBColor(255, 140, 0), "fault detected")
        }
        EventKind::Reconfigured { .. } => (Shape::Square, RGBColor(0, 90, 200), "reconfigured"),
        EventKind::Rejoined { .. } => (Shape::Circle, RGBColor(0, 160, 60), "rejoined"),
        EventKind::Restarted { .. } => (Shape::Star, RGBColor(150, 60, 200), "restarted"),
        EventKind::SafeMode { .. } => (Shape::TriangleDown, RGBColor(40, 40, 40), "safe mode"),
        EventKind::FaultSkipped { .. }
        | EventKind::ProcessExited { .. }
        | EventKind::RejoinMissed { .. }
        | EventKind::RestartFailed { .. }
        | EventKind::RestartLimit { .. } => {
            return EventStyle {
                shape: Shape::TriangleUp,
                color: RGBColor(120, 120, 120),
                label: event.kind_name().replace('_', " "),
            }
        }
    };
    EventStyle {
        shape,
        color,
        label: label.to_owned(),
    }
}
