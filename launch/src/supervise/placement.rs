//! Where a run's processes go: the `--pin` placements, the CPU each child gets, pinning a
//! running process (every thread of it), and how `--pin auto` chooses a lockstep fleet's
//! placement on the machine it runs on ([`Placement`]: by measurement, not by a constant).

use shoal_ipc::sched::cpus;

/// CPU placement of a run's processes.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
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

impl Pin {
    /// The `--pin` spelling.
    pub fn name(self) -> &'static str {
        match self {
            Pin::Auto => "auto",
            Pin::None => "none",
            Pin::OneCpu => "one-cpu",
            Pin::Spread => "spread",
        }
    }

    /// `Auto` made concrete without measuring, for a run in `realtime` (true) or lockstep
    /// (false) timing (`shoal run` measures instead: [`probe_lockstep`]).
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

    /// The placement of a fleet of `n` vehicles for `--pin pin`, in realtime (true) or
    /// lockstep (false) timing: what was asked for, else the mode's rule (realtime) or what
    /// the probe measured here and now (lockstep). `shoal run` and `shoal join` both place so.
    pub fn choose(pin: Pin, realtime: bool, n: usize) -> Self {
        match (pin, realtime) {
            (Pin::Auto, true) => Self::realtime(),
            (Pin::Auto, false) => probe_lockstep(n),
            (pin, _) => Self::asked(pin),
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

/// `--pin auto` for a lockstep fleet of `n` on this machine: its futex floor run three ways
/// (one CPU, unpinned, split; [`PROBE_ROUNDS`] times each, alternating, the best of each),
/// the fastest taken as [`Placement::from_probe`] says. Never an
/// error: a machine of one CPU has nothing to choose, and a probe that fails falls back to one
/// CPU, saying why.
pub fn probe_lockstep(n: usize) -> Placement {
    if cpus() < 2 {
        return Placement::unprobed("one CPU: nothing to choose".into());
    }
    let n = n.clamp(1, PROBE_MAX_N);
    // About 50 ms of ticks each at this machine's floor; the processes' start dominates.
    let steps = (20_000 / n as u64).clamp(200, 2_000);
    let started = std::time::Instant::now();
    // Twice each, alternating, the best of each: one run of either can meet a stall of the
    // machine (a shared VM), and a stall only ever makes a run slower.
    let measured = (|| -> anyhow::Result<(f64, f64, f64)> {
        let (mut one_cpu, mut unpinned, mut split) = (0.0f64, 0.0f64, 0.0f64);
        let floor = |pin| crate::bench::floor_ticks_per_s(n, steps, pin);
        for _ in 0..PROBE_ROUNDS {
            unpinned = unpinned.max(floor(Pin::None)?);
            one_cpu = one_cpu.max(floor(Pin::OneCpu)?);
            split = split.max(floor(Pin::Spread)?);
        }
        Ok((one_cpu, unpinned, split))
    })();
    match measured {
        Ok((one_cpu, unpinned, split)) => Placement::from_probe(PlacementProbe {
            n,
            steps,
            one_cpu_ticks_per_s: one_cpu,
            unpinned_ticks_per_s: unpinned,
            split_ticks_per_s: Some(split),
            probe_s: started.elapsed().as_secs_f64(),
        }),
        Err(e) => {
            tracing::warn!("the placement probe failed, one CPU taken: {e:#}");
            Placement::unprobed(format!("the probe failed ({e:#}): one CPU"))
        }
    }
}

/// The threads of process `pid` now (itself if they cannot be listed).
fn tids(pid: i32) -> Vec<i32> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|dir| {
            dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
                .collect()
        })
        .unwrap_or_else(|_| vec![pid])
}

/// Pins every thread of process `pid` to `cpu` (best effort: a thread that has just exited is
/// skipped, and a refused placement only costs speed).
pub fn pin_process(pid: i32, cpu: usize) {
    match shoal_ipc::sched::only(cpu) {
        Ok(set) => set_process_affinity(pid, &set),
        Err(e) => tracing::debug!(pid, cpu, "no such CPU: {e}"),
    }
}

/// Lets every thread of process `pid` run on `cpus` (best effort, as [`pin_process`]).
fn set_process_affinity(pid: i32, cpus: &rustix::thread::CpuSet) {
    for tid in tids(pid) {
        if let Err(e) = shoal_ipc::sched::set_affinity(tid, cpus) {
            tracing::debug!(pid, tid, "sched_setaffinity refused: {e}");
        }
    }
}

/// A run across hosts: when its fleet shares one CPU, the host's bridge (process `pid`, the
/// launcher: its threads and Zenoh's, made by now; any made later inherit the placement)
/// joins it there, until the returned hold is dropped (then every thread may run where it
/// could before: what the launcher does after the run, such as plots, has the machine). The
/// bridge is woken at every tick, and the measurement that put the fleet on one CPU found a
/// wake-up across CPUs dearer than sharing one (on these VMs a wake-up of an idle CPU costs
/// 50-100 us, half a Zenoh round trip). Other placements leave it be (none).
pub fn pin_bridge_with_fleet(pid: i32, pin: Pin) -> Option<BridgePin> {
    if pin != Pin::OneCpu {
        return None;
    }
    let cpu = pin.cpu_for(0)?;
    let before = shoal_ipc::sched::affinity(pid)
        .map_err(|e| tracing::debug!(pid, "sched_getaffinity refused: {e}"))
        .ok()?;
    pin_process(pid, cpu);
    tracing::debug!(cpu, "the bridge runs on the fleet's CPU");
    Some(BridgePin { pid, before })
}

/// A bridge's hold on its fleet's CPU ([`pin_bridge_with_fleet`]); dropping it lets every
/// thread of the process run where it could before.
pub struct BridgePin {
    pid: i32,
    before: rustix::thread::CpuSet,
}

impl Drop for BridgePin {
    fn drop(&mut self) {
        set_process_affinity(self.pid, &self.before);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CPUs process `pid` may run on, as the kernel lists them.
    fn cpus_allowed(pid: u32) -> String {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
        status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap()
            .trim()
            .to_owned()
    }

    #[test]
    fn a_bridge_joins_a_fleet_on_one_cpu_until_released_and_is_left_be_otherwise() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = child.id();
        let before = cpus_allowed(pid);
        for pin in [Pin::None, Pin::Spread] {
            assert!(pin_bridge_with_fleet(pid as i32, pin).is_none());
            assert_eq!(cpus_allowed(pid), before, "{pin:?}");
        }
        let hold = pin_bridge_with_fleet(pid as i32, Pin::OneCpu);
        let pinned = cpus_allowed(pid);
        drop(hold);
        let released = cpus_allowed(pid);
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(pinned, (cpus() - 1).to_string());
        assert_eq!(released, before, "the hold gives back what the process had");
    }

    #[test]
    fn a_placement_asked_for_is_kept_and_auto_follows_the_mode() {
        for realtime in [false, true] {
            for pin in [Pin::None, Pin::OneCpu, Pin::Spread] {
                let p = Placement::choose(pin, realtime, 6);
                assert_eq!(
                    (p.pin, p.probe),
                    (pin, None),
                    "{pin:?}, realtime {realtime}"
                );
                assert_eq!(p.why, format!("--pin {}", pin.name()));
            }
        }
        // (Lockstep's auto runs the probe, which starts the real binaries: tested where they
        // are built, in tests/placement.rs and by the hosts tests' `join.json`.)
        assert_eq!(Placement::choose(Pin::Auto, true, 6), Placement::realtime());
    }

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

    #[test]
    fn a_pinned_process_runs_on_its_cpu() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let cpu = cpus() - 1;
        pin_process(child.id() as i32, cpu);
        let pid = rustix::process::Pid::from_raw(child.id() as i32).unwrap();
        let set = rustix::thread::sched_getaffinity(Some(pid)).unwrap();
        assert!(set.is_set(cpu));
        assert_eq!(set.count(), 1);
        child.kill().unwrap();
        child.wait().unwrap();
    }
}
