//! Latency percentiles (hdrhistogram) as the processes report them in their stats and the
//! benchmark prints them: microseconds, with a coarse CDF for plots.

/// Latency percentiles in microseconds, with a coarse CDF for plots.
#[derive(Debug, Default, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// (latency us, fraction of samples <= it) at fixed quantiles, for CDF plots.
    pub cdf: Vec<(f64, f64)>,
}

impl Percentiles {
    /// From a histogram of nanoseconds.
    pub fn from_ns(h: &hdrhistogram::Histogram<u64>) -> Self {
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
        let cdf = [
            0.0, 0.01, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 0.995, 0.999,
            0.9999, 1.0,
        ]
        .iter()
        .map(|&q| (us(q), q))
        .collect();
        Self {
            count: h.len(),
            p50: us(0.5),
            p99: us(0.99),
            p999: us(0.999),
            max: h.max() as f64 / 1e3,
            cdf,
        }
    }
}

/// A latency histogram of nanoseconds, 1 ns .. 100 s at 3 significant digits.
pub fn histogram() -> Result<hdrhistogram::Histogram<u64>, hdrhistogram::CreationError> {
    hdrhistogram::Histogram::new_with_bounds(1, 100_000_000_000, 3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_uniform_histogram_are_its_quantiles_in_us() {
        let mut h = histogram().unwrap();
        for ns in 1..=10_000u64 {
            h.record(ns * 1000).unwrap();
        }
        let p = Percentiles::from_ns(&h);
        assert_eq!(p.count, 10_000);
        // 3 significant digits.
        assert!((p.p50 - 5000.0).abs() <= 5.0, "{}", p.p50);
        assert!((p.p99 - 9900.0).abs() <= 10.0, "{}", p.p99);
        assert!((p.max - 10_000.0).abs() <= 10.0, "{}", p.max);
        assert!(p
            .cdf
            .windows(2)
            .all(|w| w[0].0 <= w[1].0 && w[0].1 < w[1].1));
        assert_eq!(p.cdf.last().map(|c| c.1), Some(1.0));
    }
}
