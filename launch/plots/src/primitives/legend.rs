//! Legends: the framed column of entries (a glyph and a label of one or more lines) on the
//! right of every figure. Plotters' own series labels sit inside the plot and overlap the
//! data of a busy figure, hence a column of its own.

use anyhow::Result;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{draw_marker, PlotResult, Shape};
use crate::style::{FONT, GRID_BOLD, LEGEND_SIZE_PX};

/// What a legend entry shows next to its label.
pub(crate) enum Glyph {
    /// A line segment.
    Line {
        color: RGBColor,
        width_px: u32,
        dashed: bool,
    },
    /// A marker.
    Marker(Shape, RGBColor),
    /// A heading triangle pointing right.
    Heading(RGBColor),
    /// An arrow pointing right.
    Arrow(RGBColor),
    /// A note without a symbol.
    Blank,
}

/// One legend entry. Labels may contain `\n` for extra lines.
pub(crate) struct LegendItem {
    pub(crate) label: String,
    pub(crate) glyph: Glyph,
}

impl LegendItem {
    /// An entry showing a line segment.
    pub(crate) fn line(
        label: impl Into<String>,
        color: RGBColor,
        width_px: u32,
        dashed: bool,
    ) -> Self {
        LegendItem {
            label: label.into(),
            glyph: Glyph::Line {
                color,
                width_px,
                dashed,
            },
        }
    }

    /// An entry showing `glyph`.
    pub(crate) fn new(label: impl Into<String>, glyph: Glyph) -> Self {
        LegendItem {
            label: label.into(),
            glyph,
        }
    }

    /// Lines of text the entry takes (at least one, for an empty label).
    fn lines(&self) -> i32 {
        self.label.lines().count().max(1) as i32
    }
}

/// Height of one line of a legend, pixels.
const LINE_H_PX: i32 = 20;
/// Space between legend entries (and around them inside the frame), pixels.
const GAP_PX: i32 = 8;

/// Height of the framed legend of `items`, pixels.
fn legend_height_px(items: &[LegendItem]) -> i32 {
    items
        .iter()
        .map(|it| it.lines() * LINE_H_PX + GAP_PX)
        .sum::<i32>()
        + GAP_PX
}

/// Draws a framed legend at the top of `area` (a pixel-coordinate column).
pub(crate) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    items: &[LegendItem],
) -> Result<()> {
    if items.is_empty() {
        return Ok(());
    }
    let (w, _) = area.dim_in_pixel();
    let w = i32::try_from(w).unwrap_or(i32::MAX);
    let x0 = 6;
    let y0 = 12;
    let total = legend_height_px(items);
    area.draw(&Rectangle::new(
        [(x0, y0), (w - 10, y0 + total)],
        RGBColor(252, 252, 252).filled(),
    ))
    .plot("drawing legend")?;
    area.draw(&Rectangle::new(
        [(x0, y0), (w - 10, y0 + total)],
        GRID_BOLD.stroke_width(1),
    ))
    .plot("drawing legend")?;
    let text = TextStyle::from((FONT, LEGEND_SIZE_PX).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let gx0 = x0 + 10;
    let gx1 = x0 + 42;
    let gmid = (gx0 + gx1) / 2;
    let mut y = y0 + GAP_PX;
    for item in items {
        let cy = y + LINE_H_PX / 2;
        draw_glyph(area, &item.glyph, (gx0, gx1, gmid), cy)?;
        for (k, l) in item.label.lines().enumerate() {
            area.draw(&Text::new(
                l.to_string(),
                (gx1 + 10, cy + k as i32 * LINE_H_PX),
                text.clone(),
            ))
            .plot("drawing legend")?;
        }
        y += item.lines() * LINE_H_PX + GAP_PX;
    }
    Ok(())
}

/// Draws a legend glyph between pixel columns `gx0` and `gx1` (centre `gmid`) at height `cy`.
fn draw_glyph<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    glyph: &Glyph,
    (gx0, gx1, gmid): (i32, i32, i32),
    cy: i32,
) -> Result<()> {
    match glyph {
        Glyph::Line {
            color,
            width_px,
            dashed,
        } => {
            let style = ShapeStyle::from(*color).stroke_width(*width_px);
            if *dashed {
                area.draw(&DashedPathElement::new(
                    vec![(gx0, cy), (gx1, cy)],
                    7,
                    4,
                    style,
                ))
                .plot("drawing legend")?;
            } else {
                area.draw(&PathElement::new(vec![(gx0, cy), (gx1, cy)], style))
                    .plot("drawing legend")?;
            }
        }
        Glyph::Marker(shape, color) => draw_marker(area, (gmid, cy), *shape, *color, 6)?,
        Glyph::Heading(color) => {
            let pts = vec![(gmid + 10, cy), (gmid - 7, cy - 6), (gmid - 7, cy + 6)];
            let mut ring = pts.clone();
            ring.push(pts[0]);
            area.draw(&Polygon::new(pts, color.filled()))
                .plot("drawing legend")?;
            area.draw(&PathElement::new(ring, BLACK.stroke_width(1)))
                .plot("drawing legend")?;
        }
        Glyph::Arrow(color) => {
            let style = ShapeStyle::from(*color).stroke_width(2);
            area.draw(&PathElement::new(vec![(gx0, cy), (gx1 - 8, cy)], style))
                .plot("drawing legend")?;
            area.draw(&Polygon::new(
                vec![(gx1, cy), (gx1 - 10, cy - 5), (gx1 - 10, cy + 5)],
                color.filled(),
            ))
            .plot("drawing legend")?;
        }
        Glyph::Blank => {}
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_legend_is_as_tall_as_its_lines_and_gaps() {
        let items = [
            LegendItem::line("one", BLACK, 1, false),
            LegendItem::new("two\nlines", Glyph::Blank),
            LegendItem::new("", Glyph::Blank),
        ];
        // (1 + 2 + 1) lines, a gap after each entry and one at the top.
        assert_eq!(legend_height_px(&items), 4 * LINE_H_PX + 4 * GAP_PX);
    }
}
