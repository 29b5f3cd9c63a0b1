//! How `--pin auto` chooses a lockstep fleet's placement on the machine it runs on: by
//! measurement, not by a constant ([`choose`], [`probe_lockstep`]): the fleet's futex floor
//! ([`crate::floor`]) run on one CPU, left to the scheduler and split over the CPUs.

use shoal_base::mode::Mode;
use shoal_base::placement::{Pin, Placement, PlacementProbe, PROBE_MAX_N, PROBE_ROUNDS};
use shoal_ipc::sched::cpus;

/// The placement of a fleet of `n` vehicles run in `mode` for `--pin pin`: what was asked
/// for, else the mode's rule (realtime: the scheduler's) or what the probe measures here and
/// now (lockstep). `shoal run` and `shoal join` both place so.
pub fn choose(pin: Pin, mode: Mode, n: usize) -> Placement {
    match (pin, mode) {
        (Pin::Auto, Mode::Realtime) => Placement::realtime(),
        (Pin::Auto, _) => probe_lockstep(n),
        (pin, _) => Placement::asked(pin),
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
        let floor = |pin| crate::floor_run::ticks_per_s(n, steps, pin);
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

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_base::choice::Choice;

    #[test]
    fn a_placement_asked_for_is_kept_and_auto_follows_the_mode() {
        for mode in [Mode::Lockstep, Mode::Realtime] {
            for pin in [Pin::None, Pin::OneCpu, Pin::Spread] {
                let p = choose(pin, mode, 6);
                assert_eq!((p.pin, p.probe), (pin, None), "{pin:?}, {mode:?}");
                assert_eq!(p.why, format!("--pin {}", pin.name()));
            }
        }
        // (Lockstep's auto runs the probe, which starts the real binaries: tested where they
        // are built, in tests/placement.rs and by the hosts tests' `join.json`.)
        assert_eq!(choose(Pin::Auto, Mode::Realtime, 6), Placement::realtime());
    }
}
