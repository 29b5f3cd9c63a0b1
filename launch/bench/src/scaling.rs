//! The lines of the benchmark's scaling figure (drawn by `shoal_plots::scaling`):
//! vehicle-steps per second (a lockstep case's ticks/s times its N) against the fleet size,
//! one line per transport and placement.

use crate::records::CaseRecord;
pub use shoal_plots::scaling::Series;

/// The figure's lines from the lockstep records that did not fail: one per transport and
/// placement (`iceoryx2 (one-cpu)`), a point per N.
pub(crate) fn series_of(records: &[CaseRecord]) -> Vec<Series> {
    let mut lines: Vec<Series> = Vec::new();
    for r in records
        .iter()
        .filter(|r| r.mode == "lockstep" && r.error.is_none() && r.ticks_per_s > 0.0)
    {
        let label = if r.transport.starts_with("futex-floor") || r.transport == "in-process" {
            r.transport.clone()
        } else {
            format!("{} ({})", r.transport, r.pin)
        };
        let point = (r.n as f64, r.ticks_per_s * r.n as f64);
        match lines.iter_mut().find(|(l, _)| *l == label) {
            Some((_, pts)) => pts.push(point),
            None => lines.push((label, vec![point])),
        }
    }
    for (_, pts) in &mut lines {
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::Transport;
    use shoal_ipc::percentiles::Percentiles;

    fn record(t: Transport, n: usize, ticks_per_s: f64, pin: &str) -> CaseRecord {
        let mut r = CaseRecord::lockstep(t, n, 100, &Percentiles::default());
        r.ticks_per_s = ticks_per_s;
        r.pin = pin.into();
        r
    }

    #[test]
    fn each_transport_and_placement_is_a_line_of_vehicle_steps_per_second_by_n() {
        let records = vec![
            record(Transport::Iceoryx2, 64, 4_000.0, "none"),
            record(Transport::Iceoryx2, 6, 50_000.0, "one-cpu"),
            record(Transport::Iceoryx2, 16, 20_000.0, "none"),
            record(Transport::FloorPinned, 6, 80_000.0, "one-cpu"),
            record(Transport::FloorPinned, 64, 6_000.0, "one-cpu"),
            CaseRecord::failed(Transport::Uds, "lockstep", 6, 100, &anyhow::anyhow!("x")),
        ];
        let s = series_of(&records);
        let labels: Vec<&str> = s.iter().map(|(l, _)| l.as_str()).collect();
        assert_eq!(
            labels,
            [
                "iceoryx2 (none)",
                "iceoryx2 (one-cpu)",
                "futex-floor-pinned"
            ]
        );
        assert_eq!(s[0].1, vec![(16.0, 320_000.0), (64.0, 256_000.0)]);
        assert_eq!(s[2].1, vec![(6.0, 480_000.0), (64.0, 384_000.0)]);
    }
}
