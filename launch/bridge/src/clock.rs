//! The joining host's reading of the coordinator's host's clock. Two machines' CLOCK_MONOTONIC
//! share neither origin nor tick, and a realtime run needs one t0 on both: the joining host asks
//! the coordinator's host for its clock a few times and keeps the exchange with the shortest
//! round trip (Cristian's method, as NTP's clock filter): the remote clock was read somewhere
//! within that round trip, so taking its middle errs by at most half of it. A start sent as a
//! lead from "now" instead (what the bridge did first) arrives late by the whole one-way delay
//! and whatever kept the receiver from reading it, which at 10x time scale on a busy machine
//! was past the coordinator's staleness bound (3 steps, 3 ms): the remote vehicles' states all
//! read as stale, and a vehicle lost on a cut link could never rejoin.
//!
//! Pure: the exchanges are measured by the caller (`join.rs`) and passed in.

/// One exchange: this host's clock when the question left and when the answer came, and the
/// other host's clock in the answer (ns, each on its own host's CLOCK_MONOTONIC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockSample {
    /// Local clock, the question sent.
    pub sent_ns: u64,
    /// Remote clock, as answered.
    pub remote_ns: u64,
    /// Local clock, the answer received.
    pub received_ns: u64,
}

impl ClockSample {
    /// The exchange's round trip, ns (None if the local clock went back: not a sample).
    pub fn round_trip_ns(&self) -> Option<u64> {
        self.received_ns.checked_sub(self.sent_ns)
    }
}

/// The remote clock against the local one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockOffset {
    /// Remote clock minus local clock, ns.
    pub remote_minus_local_ns: i64,
    /// The round trip of the exchange it was read from, ns: the estimate is within half of it
    /// of the truth (however the delay split between the two ways).
    pub round_trip_ns: u64,
}

impl ClockOffset {
    /// From the exchange with the shortest round trip; None without a valid one.
    pub fn estimate(samples: &[ClockSample]) -> Option<Self> {
        let best = samples
            .iter()
            .filter_map(|s| s.round_trip_ns().map(|rtt| (rtt, s)))
            .min_by_key(|(rtt, _)| *rtt)?;
        let (rtt, s) = best;
        // The middle of the exchange on the local clock, without overflow.
        let middle_ns = s.sent_ns as i128 + (rtt / 2) as i128;
        let offset = s.remote_ns as i128 - middle_ns;
        Some(Self {
            remote_minus_local_ns: i64::try_from(offset).ok()?,
            round_trip_ns: rtt,
        })
    }

    /// A remote clock reading on the local clock (saturating at the clock's ends).
    pub fn to_local_ns(&self, remote_ns: u64) -> u64 {
        let local = remote_ns as i128 - self.remote_minus_local_ns as i128;
        local.clamp(0, u64::MAX as i128) as u64
    }

    /// At most this far from the truth, ns.
    pub fn uncertainty_ns(&self) -> u64 {
        self.round_trip_ns.div_ceil(2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// An exchange starting at local `sent_ns`, taking `out_ns` there and `back_ns` back, with
    /// the remote clock `offset_ns` ahead.
    fn exchange(sent_ns: u64, out_ns: u64, back_ns: u64, offset_ns: i64) -> ClockSample {
        ClockSample {
            sent_ns,
            remote_ns: (sent_ns as i64 + out_ns as i64 + offset_ns) as u64,
            received_ns: sent_ns + out_ns + back_ns,
        }
    }

    #[test]
    fn the_shortest_round_trip_decides_and_a_symmetric_one_is_exact() {
        // The remote clock 0.4 ms behind.
        let samples = [
            exchange(1_000_000, 9_000, 1_000, -400_000),
            exchange(1_020_000, 300, 300, -400_000),
            exchange(1_030_000, 50, 20_000, -400_000),
        ];
        let o = ClockOffset::estimate(&samples).unwrap();
        assert_eq!(o.round_trip_ns, 600);
        assert_eq!(o.remote_minus_local_ns, -400_000);
        assert_eq!(o.to_local_ns(1_000_000), 1_400_000);
        // The first one errs by half its asymmetry, within half its round trip.
        let first = ClockOffset::estimate(&samples[..1]).unwrap();
        assert_eq!(first.remote_minus_local_ns, -400_000 + 4_000);
        assert!(4_000 <= first.uncertainty_ns());
    }

    #[test]
    fn without_a_valid_exchange_there_is_no_estimate() {
        assert_eq!(ClockOffset::estimate(&[]), None);
        let back_in_time = ClockSample {
            sent_ns: 10,
            remote_ns: 5,
            received_ns: 9,
        };
        assert_eq!(ClockOffset::estimate(&[back_in_time]), None);
    }

    proptest! {
        /// However the delays split, the estimate is within half the chosen round trip of the
        /// true offset, and mapping a remote reading back is that exact shift.
        #[test]
        fn the_estimate_is_within_half_its_round_trip_of_the_truth(
            offset_ns in -1_000_000_000_000i64..1_000_000_000_000,
            delays in prop::collection::vec((0u64..50_000_000, 0u64..50_000_000), 1..20),
        ) {
            let start = 2_000_000_000_000u64;
            let samples: Vec<ClockSample> = delays
                .iter()
                .enumerate()
                .map(|(k, &(out, back))| exchange(start + k as u64 * 100_000_000, out, back, offset_ns))
                .collect();
            let o = ClockOffset::estimate(&samples).unwrap();
            let shortest = delays.iter().map(|(a, b)| a + b).min().unwrap();
            prop_assert_eq!(o.round_trip_ns, shortest);
            let err = (o.remote_minus_local_ns - offset_ns).unsigned_abs();
            prop_assert!(err <= o.uncertainty_ns(), "error {} ns, bound {} ns", err, o.uncertainty_ns());
            let remote = 3_000_000_000_000u64;
            prop_assert_eq!(
                o.to_local_ns(remote) as i128,
                remote as i128 - o.remote_minus_local_ns as i128
            );
        }
    }
}
