//! Decimation: a run of 200 s at 100 Hz has 20,000 samples per vehicle and series, far more
//! than the ~1000 pixels of a plot's width; drawing them all makes SVGs of megabytes and PNGs
//! that take seconds. These keep at most about [`MAX_POINTS`] per series.

/// Upper bound on the points drawn per series (longer series are decimated).
pub(crate) const MAX_POINTS: usize = 2000;

/// Decimates a time series to at most about `max_points` points, keeping each bucket's
/// minimum and maximum (in time order) so spikes survive. Non-finite samples are dropped.
pub(crate) fn decimate_minmax(t: &[f64], y: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let n = t.len().min(y.len());
    let finite = |i: usize| t[i].is_finite() && y[i].is_finite();
    if n <= max_points {
        return (0..n)
            .filter(|&i| finite(i))
            .map(|i| (t[i], y[i]))
            .collect();
    }
    let buckets = (max_points / 2).max(1);
    let size = n.div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    let mut start = 0;
    while start < n {
        let end = (start + size).min(n);
        let mut lo: Option<usize> = None;
        let mut hi: Option<usize> = None;
        for i in (start..end).filter(|&i| finite(i)) {
            if lo.is_none_or(|j| y[i] < y[j]) {
                lo = Some(i);
            }
            if hi.is_none_or(|j| y[i] > y[j]) {
                hi = Some(i);
            }
        }
        if let (Some(a), Some(b)) = (lo, hi) {
            let (first, second) = if a <= b { (a, b) } else { (b, a) };
            out.push((t[first], y[first]));
            if second != first {
                out.push((t[second], y[second]));
            }
        }
        start = end;
    }
    out
}

/// Decimates a path by taking every k-th point, keeping the last one so the path ends where
/// the vehicle did. (Min/max per bucket would make no sense for a path: it has two
/// coordinates.)
pub(crate) fn decimate_path(x: &[f64], y: &[f64], max_points: usize) -> Vec<(f64, f64)> {
    let n = x.len().min(y.len());
    if n == 0 {
        return Vec::new();
    }
    let stride = n.div_ceil(max_points.max(2) - 1).max(1);
    let mut out: Vec<(f64, f64)> = (0..n)
        .step_by(stride)
        .filter(|&i| x[i].is_finite() && y[i].is_finite())
        .map(|i| (x[i], y[i]))
        .collect();
    let last = n - 1;
    if !last.is_multiple_of(stride) && x[last].is_finite() && y[last].is_finite() {
        out.push((x[last], y[last]));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_bounds_points_and_keeps_extremes() {
        let n = 100_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let mut y: Vec<f64> = t.iter().map(|t| t.sin()).collect();
        y[54_321] = 50.0;
        y[77_777] = -50.0;
        let d = decimate_minmax(&t, &y, MAX_POINTS);
        assert!(d.len() <= MAX_POINTS + 2, "{}", d.len());
        assert!(d.iter().any(|p| p.1 == 50.0) && d.iter().any(|p| p.1 == -50.0));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        let p = decimate_path(&t, &y, MAX_POINTS);
        assert!(p.len() <= MAX_POINTS + 1);
        assert_eq!(p.last(), Some(&(t[n - 1], y[n - 1])));
    }

    #[test]
    fn a_short_series_is_kept_whole_except_its_non_finite_samples() {
        let t = [0.0, 1.0, 2.0, 3.0, 4.0];
        let y = [1.0, f64::NAN, 3.0, f64::INFINITY, 5.0];
        assert_eq!(
            decimate_minmax(&t, &y, 10),
            vec![(0.0, 1.0), (2.0, 3.0), (4.0, 5.0)]
        );
        let x = [0.0, 1.0, f64::NAN, 3.0];
        assert_eq!(
            decimate_path(&x, &[0.0; 4], 10),
            vec![(0.0, 0.0), (1.0, 0.0), (3.0, 0.0)]
        );
    }

    #[test]
    fn every_bucket_keeps_its_minimum_and_maximum_in_time_order() {
        // Ten samples into two buckets of five: each bucket gives its min and max, the earlier
        // of the two first.
        let t: Vec<f64> = (0..10).map(f64::from).collect();
        let y = [0.0, 9.0, -3.0, 1.0, 2.0, 5.0, 4.0, 4.0, -7.0, 6.0];
        assert_eq!(
            decimate_minmax(&t, &y, 4),
            vec![(1.0, 9.0), (2.0, -3.0), (8.0, -7.0), (9.0, 6.0)]
        );
        // A flat bucket gives one point, not two.
        assert_eq!(
            decimate_minmax(&t, &[1.0; 10], 4),
            vec![(0.0, 1.0), (5.0, 1.0)]
        );
    }

    #[test]
    fn a_long_path_is_strided_and_ends_at_its_last_point() {
        let n = 10_001;
        let x: Vec<f64> = (0..n).map(f64::from).collect();
        let y: Vec<f64> = x.iter().map(|x| -x).collect();
        let p = decimate_path(&x, &y, 100);
        assert!(p.len() <= 101, "{}", p.len());
        assert_eq!(p.first(), Some(&(0.0, 0.0)));
        assert_eq!(p.last(), Some(&(10_000.0, -10_000.0)));
        assert!(p.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(decimate_path(&[], &[], 100).is_empty());
    }
}
