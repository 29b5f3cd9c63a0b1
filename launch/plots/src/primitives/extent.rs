//! Data extents and the axis ranges made of them: a running min/max of finite values
//! ([`Extent`]) padded into a linear range, a 2-D box ([`Bounds`]) for the x-y plots, and the
//! decade range of a log axis ([`log_range`]).

use std::ops::Range;

/// Values at or below zero are clamped to this floor on log-scale axes (a converged shape
/// error is exactly 0 in lockstep runs, and log(0) has no place on an axis).
pub(crate) const LOG_FLOOR: f64 = 1e-16;

/// Running min/max of finite values.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Extent {
    pub(crate) lo: f64,
    pub(crate) hi: f64,
}

impl Extent {
    /// An extent of nothing yet.
    pub(crate) fn new() -> Self {
        Extent {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }

    /// Widens the extent to `v` (non-finite values are ignored).
    pub(crate) fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    /// Widens the extent to every value of `vs`.
    pub(crate) fn add_all(&mut self, vs: &[f64]) {
        for &v in vs {
            self.add(v);
        }
    }

    /// True if no finite value was added.
    pub(crate) fn is_empty(&self) -> bool {
        self.lo > self.hi
    }

    /// The extent with 5 % padding; degenerate extents get a sensible width (a constant
    /// series would otherwise give an axis of zero width).
    pub(crate) fn padded(&self) -> Range<f64> {
        if self.is_empty() {
            return -1.0..1.0;
        }
        let span = self.hi - self.lo;
        let scale = self.lo.abs().max(self.hi.abs());
        if span <= (scale * 1e-6).max(1e-9) {
            let mid = 0.5 * (self.lo + self.hi);
            let half = (0.1 * scale).max(0.5);
            return (mid - half)..(mid + half);
        }
        (self.lo - 0.05 * span)..(self.hi + 0.05 * span)
    }
}

/// A 2-D bounding box.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Bounds {
    pub(crate) x: Extent,
    pub(crate) y: Extent,
}

impl Bounds {
    /// A box of nothing yet.
    pub(crate) fn new() -> Self {
        Bounds {
            x: Extent::new(),
            y: Extent::new(),
        }
    }

    /// Widens the box to the point (x, y) if both coordinates are finite (a point with one
    /// finite coordinate would stretch one axis to a place nothing is drawn).
    pub(crate) fn add(&mut self, x: f64, y: f64) {
        if x.is_finite() && y.is_finite() {
            self.x.add(x);
            self.y.add(y);
        }
    }
}

/// The decade range covering `ext` (positive values) for a log axis.
pub(crate) fn log_range(ext: Extent) -> Range<f64> {
    if ext.is_empty() {
        return LOG_FLOOR..1.0;
    }
    let lo = 10f64.powf(ext.lo.max(LOG_FLOOR).log10().floor());
    let mut hi = 10f64.powf(ext.hi.max(LOG_FLOOR).log10().ceil());
    if hi <= lo {
        hi = lo * 10.0;
    }
    lo..hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn extent(vs: &[f64]) -> Extent {
        let mut e = Extent::new();
        e.add_all(vs);
        e
    }

    #[test]
    fn an_extent_ignores_non_finite_values_and_pads_by_five_percent() {
        let e = extent(&[f64::NAN, 2.0, f64::INFINITY, 12.0]);
        assert_eq!((e.lo, e.hi), (2.0, 12.0));
        assert_eq!(e.padded(), 1.5..12.5);
        assert!(extent(&[f64::NAN]).is_empty());
        assert_eq!(Extent::new().padded(), -1.0..1.0);
    }

    #[test]
    fn a_constant_series_gets_an_axis_of_some_width_around_it() {
        assert_eq!(extent(&[0.0, 0.0]).padded(), -0.5..0.5);
        let r = extent(&[100.0]).padded();
        assert_eq!(r, 90.0..110.0);
    }

    #[test]
    fn bounds_take_only_points_with_both_coordinates_finite() {
        let mut b = Bounds::new();
        b.add(1.0, f64::NAN);
        assert!(b.x.is_empty() && b.y.is_empty());
        b.add(1.0, -2.0);
        b.add(3.0, 4.0);
        assert_eq!((b.x.lo, b.x.hi, b.y.lo, b.y.hi), (1.0, 3.0, -2.0, 4.0));
    }

    #[test]
    fn a_log_range_covers_whole_decades_and_clamps_at_the_floor() {
        let r = log_range(extent(&[0.02, 300.0]));
        assert_relative_eq!(r.start, 0.01, max_relative = 1e-12);
        assert_relative_eq!(r.end, 1000.0, max_relative = 1e-12);
        // One exact power of ten still gets a decade.
        let r = log_range(extent(&[10.0]));
        assert_relative_eq!(r.start, 10.0, max_relative = 1e-12);
        assert_relative_eq!(r.end, 100.0, max_relative = 1e-12);
        let r = log_range(extent(&[0.0, 1.0]));
        assert_relative_eq!(r.start, LOG_FLOOR, max_relative = 1e-9);
        assert_relative_eq!(r.end, 1.0, max_relative = 1e-12);
        assert_eq!(log_range(Extent::new()), LOG_FLOOR..1.0);
    }
}
