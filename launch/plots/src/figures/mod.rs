//! The six figures of a run, laid out like those of Yang & Zhang, "Geometric Formation Control
//! for AUVs": trajectories ([`trajectories`]), velocities, heading and inputs against time
//! ([`time_series`]), the desired shape ([`shape`]) and the formation errors ([`errors`]).

mod errors;
mod shape;
mod time_series;
mod trajectories;

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::load::Run;
use super::output::Draw;
use super::primitives::LegendItem;
use super::style::vehicle_color;

/// One figure of a run.
pub(crate) enum RunFigure<'a> {
    Trajectories(&'a Run),
    Velocities(&'a Run),
    Heading(&'a Run),
    Shape(&'a Run),
    Errors(&'a Run),
    Inputs(&'a Run),
}

impl Draw for RunFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        match self {
            RunFigure::Trajectories(run) => trajectories::draw_trajectories(root, run),
            RunFigure::Velocities(run) => time_series::draw_velocities(root, run),
            RunFigure::Heading(run) => time_series::draw_heading(root, run),
            RunFigure::Shape(run) => shape::draw_shape(root, run),
            RunFigure::Errors(run) => errors::draw_errors(root, run),
            RunFigure::Inputs(run) => time_series::draw_inputs(root, run),
        }
    }
}

/// A legend entry per vehicle, in its colour.
fn vehicle_legend(run: &Run) -> Vec<LegendItem> {
    run.vehicles
        .iter()
        .enumerate()
        .map(|(k, v)| LegendItem::line(format!("vehicle {}", v.id), vehicle_color(k), 3, false))
        .collect()
}
