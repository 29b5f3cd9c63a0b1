//! Where a run's processes go: the `--pin` placements ([`Pin`]), the CPU each child gets, and
//! what a run's placement was and why ([`Placement`], `summary.json`'s `placement`). The probe
//! that chooses `--pin auto`'s placement by measurement is `shoal_supervise::probe`.

use crate::choice::Choice;
use shoal_ipc::sched::cpus;

/// SCHED_FIFO priority realtime processes ask for unless `--rt-priority` says otherwise.
pub const DEFAULT_RT_PRIORITY: u32 = 10;

/// CPU placement of a run's processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pin {
    /// The measured best for the mode: lockstep, whichever of `one-cpu`, `none` and `spread`
    /// runs the fleet's futex floor fastest on this machine, measured at the start of the run
    /// (a tick is a chain of wake-ups: on one Intel guest a cross-vCPU wake-up cost ~50 us and
    /// one CPU won 3.5x; on an AMD one the scheduler's placement wins from a few vehicles on);
    /// `none` for realtime (vehicles due at the same instant run on both CPUs at once).
    Auto,
    /// Leave placement to the scheduler.
    None,
    /// Every child on the last CPU: wake-ups stay on one core (cheap on these VMs), the other
    /// core is left to the launcher and the rest of the machine.
    OneCpu,
    /// The fleet split over the CPUs: the coordinator on CPU 0, vehicles round-robin over all
    /// CPUs, so each CPU runs its own share and a tick's wake-all crosses to each other CPU
    /// once (the kernel queues the wake-ups of one CPU behind one interrupt).
    Spread,
}

impl Choice for Pin {
    const ALL: &'static [Self] = &[Pin::Auto, Pin::None, Pin::OneCpu, Pin::Spread];

    fn name(self) -> &'static str {
        match self {
            Pin::Auto => "auto",
            Pin::None => "none",
            Pin::OneCpu => "one-cpu",
            Pin::Spread => "spread",
        }
    }

    fn about(self) -> &'static str {
        match self {
            Pin::Auto => {
                "lockstep: whichever of one-cpu, none and spread runs the fleet's futex floor \
                 fastest here, measured at the start; realtime: none"
            }
            Pin::None => "leave placement to the scheduler",
            Pin::OneCpu => "every child on the last CPU (wake-ups stay on one core)",
            Pin::Spread => "the coordinator on CPU 0, vehicles round-robin over all CPUs",
        }
    }
}

impl std::fmt::Display for Pin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Pin {
    /// `Auto` made concrete without measuring, for a run in `realtime` (true) or lockstep
    /// (false) timing (`shoal run` measures instead: `shoal_supervise::probe`).
    pub fn resolve(self, realtime: bool) -> Pin {
        match (self, realtime) {
            (Pin::Auto, false) => Pin::OneCpu,
            (Pin::Auto, true) => Pin::None,
            (pin, _) => pin,
        }
    }

    /// The CPU for child number `index` (0 = coordinator) on a machine of `cpus` CPUs; `Auto`
    /// is placed as for lockstep (resolve it first).
    pub fn cpu_among(self, index: usize, cpus: usize) -> Option<usize> {
        let cpus = cpus.max(1);
        match self.resolve(false) {
            Pin::Auto | Pin::None => None,
            Pin::OneCpu => Some(cpus - 1),
            Pin::Spread => Some(index % cpus),
        }
    }

    /// [`Pin::cpu_among`] the CPUs of this machine.
    pub fn cpu_for(self, index: usize) -> Option<usize> {
        self.cpu_among(index, cpus())
    }
}

/// What a run's placement is and why (`summary.json`'s `placement`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Placement {
    /// The placement the processes got.
    pub pin: Pin,
    /// Why: asked for, the mode's rule, or the probe's figures.
    pub why: String,
    /// Lockstep `--pin auto`: what was measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probe: Option<PlacementProbe>,
}

/// The futex floor of a lockstep fleet (N + 1 processes waking each other, no work) run on one
/// CPU, left to the scheduler and split over the CPUs, at the start of a run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlacementProbe {
    /// Vehicles of the probe (the fleet's, at most [`PROBE_MAX_N`]).
    pub n: usize,
    /// Ticks of each probe.
    pub steps: u64,
    /// Ticks per second, every process on one CPU.
    pub one_cpu_ticks_per_s: f64,
    /// Ticks per second, placement left to the scheduler.
    pub unpinned_ticks_per_s: f64,
    /// Ticks per second, the fleet split over the CPUs (`spread`; absent from summaries of
    /// runs before it was probed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_ticks_per_s: Option<f64>,
    /// Wall time of the whole probe, s.
    pub probe_s: f64,
}

/// Largest fleet the probe starts (a larger one is probed at this size: the placement's
/// ranking no longer changes, and the probe stays well under a second).
pub const PROBE_MAX_N: usize = 64;

/// Runs of each placement in a probe (the best counts).
pub const PROBE_ROUNDS: usize = 2;

/// How much faster another placement must run the floor to be taken over one CPU (within
/// that, one CPU leaves the others to the rest of the machine).
pub const UNPINNED_MARGIN: f64 = 1.05;

impl Placement {
    /// A placement the user asked for.
    pub fn asked(pin: Pin) -> Self {
        Self {
            pin,
            why: format!("--pin {}", pin.name()),
            probe: None,
        }
    }

    /// `--pin auto` of a realtime run.
    pub fn realtime() -> Self {
        Self {
            pin: Pin::None,
            why: "realtime: left to the scheduler (vehicles due at the same instant use every CPU)"
                .into(),
            probe: None,
        }
    }

    /// `--pin auto` of a lockstep run from the probe's figures: the faster of the scheduler's
    /// placement and the split if it ran the floor at least [`UNPINNED_MARGIN`] times faster
    /// than one CPU, else one CPU.
    pub fn from_probe(probe: PlacementProbe) -> Self {
        let one = probe.one_cpu_ticks_per_s.max(1e-9);
        let (other, other_rate) = match probe.split_ticks_per_s {
            Some(split) if split > probe.unpinned_ticks_per_s => (Pin::Spread, split),
            _ => (Pin::None, probe.unpinned_ticks_per_s),
        };
        let ratio = other_rate / one;
        let (pin, verdict) = if ratio >= UNPINNED_MARGIN {
            (
                other,
                match other {
                    Pin::Spread => "the split over the CPUs is fastest",
                    _ => "the scheduler's placement is fastest",
                },
            )
        } else {
            (Pin::OneCpu, "one CPU is as fast or faster")
        };
        let split = probe
            .split_ticks_per_s
            .map_or(String::new(), |t| format!(", {t:.0} split over the CPUs"));
        Self {
            pin,
            why: format!(
                "measured: the futex floor of {} vehicles ran {:.0} ticks/s on one CPU, {:.0} left to the scheduler{split} (best other / one CPU {ratio:.2}x): {verdict}",
                probe.n, probe.one_cpu_ticks_per_s, probe.unpinned_ticks_per_s
            ),
            probe: Some(probe),
        }
    }

    /// `--pin auto` of a lockstep run whose probe could not run (one CPU, or an error).
    pub fn unprobed(why: String) -> Self {
        Self {
            pin: Pin::OneCpu,
            why,
            probe: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn probe(one_cpu: f64, unpinned: f64) -> PlacementProbe {
        PlacementProbe {
            n: 16,
            steps: 1000,
            one_cpu_ticks_per_s: one_cpu,
            unpinned_ticks_per_s: unpinned,
            split_ticks_per_s: None,
            probe_s: 0.2,
        }
    }

    #[test]
    fn auto_takes_the_split_when_it_beats_both_others_and_says_so() {
        let with_split = |split| PlacementProbe {
            split_ticks_per_s: Some(split),
            ..probe(8_000.0, 9_000.0)
        };
        let p = Placement::from_probe(with_split(11_000.0));
        assert_eq!(p.pin, Pin::Spread);
        assert!(
            p.why.contains("11000 split over the CPUs") && p.why.contains("1.38x"),
            "{}",
            p.why
        );
        // The scheduler's placement ahead of the split: it is taken.
        assert_eq!(Placement::from_probe(with_split(8_500.0)).pin, Pin::None);
        // Neither 5 % ahead of one CPU: one CPU.
        let close = PlacementProbe {
            split_ticks_per_s: Some(8_300.0),
            ..probe(8_000.0, 8_100.0)
        };
        assert_eq!(Placement::from_probe(close).pin, Pin::OneCpu);
        // An older summary, without the split, still reads.
        let mut json = serde_json::to_value(probe(1.0, 2.0)).unwrap();
        assert!(json.get("split_ticks_per_s").is_none());
        json["n"] = 16.into();
        let old: PlacementProbe = serde_json::from_value(json).unwrap();
        assert_eq!(old.split_ticks_per_s, None);
    }

    #[test]
    fn auto_takes_the_schedulers_placement_only_when_it_runs_the_floor_5_percent_faster() {
        // This AMD guest at N = 16: the scheduler's placement 1.32x faster.
        let p = Placement::from_probe(probe(29_004.0, 38_378.0));
        assert_eq!(p.pin, Pin::None);
        assert!(
            p.why.contains("1.32x") && p.why.contains("16 vehicles"),
            "{}",
            p.why
        );
        // An Intel guest where a cross-vCPU wake-up cost ~50 us.
        assert_eq!(
            Placement::from_probe(probe(73_634.0, 8_579.0)).pin,
            Pin::OneCpu
        );
        // Within the margin: one CPU, which leaves the others free.
        assert_eq!(
            Placement::from_probe(probe(10_000.0, 10_400.0)).pin,
            Pin::OneCpu
        );
        assert_eq!(
            Placement::from_probe(probe(10_000.0, 10_500.0)).pin,
            Pin::None
        );
        // A floor that measured nothing cannot win.
        assert_eq!(Placement::from_probe(probe(0.0, 0.0)).pin, Pin::OneCpu);
        let json = serde_json::to_value(&p).unwrap();
        assert_eq!(json["pin"], "none");
        assert_eq!(serde_json::from_value::<Placement>(json).unwrap(), p);
    }

    #[test]
    fn auto_is_one_cpu_for_lockstep_and_none_for_realtime_and_explicit_choices_stay() {
        assert_eq!(Pin::Auto.resolve(false), Pin::OneCpu);
        assert_eq!(Pin::Auto.resolve(true), Pin::None);
        for p in [Pin::None, Pin::OneCpu, Pin::Spread] {
            assert_eq!(p.resolve(true), p);
            assert_eq!(p.resolve(false), p);
            let json = serde_json::to_value(p).unwrap();
            assert_eq!(json, p.name());
            assert_eq!(serde_json::from_value::<Pin>(json).unwrap(), p);
        }
    }

    #[test]
    fn one_cpu_takes_the_last_cpu_and_spread_deals_children_round_robin() {
        assert_eq!(Pin::OneCpu.cpu_among(0, 2), Some(1));
        assert_eq!(Pin::OneCpu.cpu_among(7, 4), Some(3));
        assert_eq!(
            Pin::Auto.cpu_among(3, 2),
            Some(1),
            "auto places as lockstep"
        );
        let spread: Vec<_> = (0..5).map(|i| Pin::Spread.cpu_among(i, 2)).collect();
        assert_eq!(spread, [Some(0), Some(1), Some(0), Some(1), Some(0)]);
        assert_eq!(Pin::None.cpu_among(1, 2), None);
        assert_eq!(Pin::OneCpu.cpu_among(0, 0), Some(0), "a machine has a CPU");
    }
}
