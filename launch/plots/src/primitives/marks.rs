//! Marks drawn on a chart: pixel-sized markers (event and slot markers, legend glyphs) and
//! curves in data coordinates, solid or dashed.

use anyhow::Result;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::PlotResult;

/// The shape of a marker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Shape {
    Circle,
    Square,
    Diamond,
    Cross,
    Star,
    TriangleUp,
    TriangleDown,
}

/// Vertices (pixel offsets, y down) of a polygonal marker of radius `s` (none for the circle
/// and the cross, which are not polygons).
fn marker_polygon(shape: Shape, s: i32) -> Vec<(i32, i32)> {
    match shape {
        Shape::Square => vec![(-s, -s), (s, -s), (s, s), (-s, s)],
        // The pointed shapes reach one pixel further so they look as big as the square.
        Shape::Diamond => vec![(0, -s - 1), (s + 1, 0), (0, s + 1), (-s - 1, 0)],
        Shape::TriangleUp => vec![(0, -s - 1), (s + 1, s), (-s - 1, s)],
        Shape::TriangleDown => vec![(0, s + 1), (s + 1, -s), (-s - 1, -s)],
        Shape::Star => (0..10)
            .map(|k| {
                let radius_px = if k % 2 == 0 {
                    f64::from(s) * 1.5
                } else {
                    f64::from(s) * 0.6
                };
                let a = -std::f64::consts::FRAC_PI_2 + f64::from(k) * std::f64::consts::PI / 5.0;
                (
                    (radius_px * a.cos()).round() as i32,
                    (radius_px * a.sin()).round() as i32,
                )
            })
            .collect(),
        Shape::Circle | Shape::Cross => Vec::new(),
    }
}

/// Draws a marker of radius `s` pixels centred on `at` (in the area's own coordinates), with
/// a black edge so it stands out on a curve of its own colour.
pub(crate) fn draw_marker<DB, CT>(
    area: &DrawingArea<DB, CT>,
    at: CT::From,
    shape: Shape,
    color: RGBColor,
    s: i32,
) -> Result<()>
where
    DB: DrawingBackend,
    CT: CoordTranslate,
    CT::From: Clone,
{
    let edge = BLACK.stroke_width(1);
    match shape {
        Shape::Circle => area
            .draw(
                &(EmptyElement::at(at)
                    + Circle::new((0, 0), s, color.filled())
                    + Circle::new((0, 0), s, edge)),
            )
            .plot("drawing marker"),
        Shape::Cross => {
            let w = ShapeStyle::from(color).stroke_width(3);
            area.draw(
                &(EmptyElement::at(at)
                    + PathElement::new(vec![(-s, -s), (s, s)], w)
                    + PathElement::new(vec![(-s, s), (s, -s)], w)),
            )
            .plot("drawing marker")
        }
        _ => {
            let pts = marker_polygon(shape, s);
            let mut ring = pts.clone();
            ring.extend(pts.first().copied());
            area.draw(
                &(EmptyElement::at(at)
                    + Polygon::new(pts, color.filled())
                    + PathElement::new(ring, edge)),
            )
            .plot("drawing marker")
        }
    }
}

/// A line in data coordinates.
pub(crate) struct Curve {
    pub(crate) pts: Vec<(f64, f64)>,
    pub(crate) color: RGBColor,
    pub(crate) width_px: u32,
    pub(crate) dashed: bool,
}

impl Curve {
    /// A solid line through `pts`.
    pub(crate) fn solid(pts: Vec<(f64, f64)>, color: RGBColor, width_px: u32) -> Self {
        Curve {
            pts,
            color,
            width_px,
            dashed: false,
        }
    }

    /// A dashed line through `pts`.
    pub(crate) fn dashed(pts: Vec<(f64, f64)>, color: RGBColor, width_px: u32) -> Self {
        Curve {
            pts,
            color,
            width_px,
            dashed: true,
        }
    }
}

/// Draws a curve on a chart's plotting area; a curve of fewer than two points draws nothing.
pub(crate) fn draw_curve<DB, CT>(area: &DrawingArea<DB, CT>, c: &Curve) -> Result<()>
where
    DB: DrawingBackend,
    CT: CoordTranslate<From = (f64, f64)>,
{
    if c.pts.len() < 2 {
        return Ok(());
    }
    let style = ShapeStyle::from(c.color).stroke_width(c.width_px);
    if c.dashed {
        area.draw(&DashedPathElement::new(c.pts.iter().copied(), 9, 6, style))
            .plot("drawing dashed line")
    } else {
        area.draw(&PathElement::new(c.pts.clone(), style))
            .plot("drawing line")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygon_markers_have_their_vertices_and_round_ones_none() {
        assert_eq!(marker_polygon(Shape::Square, 3).len(), 4);
        assert_eq!(marker_polygon(Shape::Diamond, 3).len(), 4);
        assert_eq!(marker_polygon(Shape::TriangleUp, 3).len(), 3);
        assert_eq!(marker_polygon(Shape::TriangleDown, 3).len(), 3);
        let star = marker_polygon(Shape::Star, 4);
        assert_eq!(star.len(), 10);
        // The first point is the top tip (pixel y is down), 1.5 s out.
        assert_eq!(star[0], (0, -6));
        assert!(marker_polygon(Shape::Circle, 3).is_empty());
        assert!(marker_polygon(Shape::Cross, 3).is_empty());
    }
}
