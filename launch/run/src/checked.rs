//! A run's options checked against its scenario ([`Checked`]): what `shoal run` refuses
//! before it writes anything, and what the checks resolve (every fault, the remote vehicles).

use crate::options::RunOptions;
use anyhow::Result;
use shoal_base::error::BadInput;
use shoal_base::mode::Mode;
use shoal_bridge::handshake::RemoteOptions;
use shoal_core::faults::{Fault, Target};
use shoal_core::scenario::Scenario;

/// A run's options checked against its scenario: every fault to inject (the scenario's and
/// the options', in time order) and, across hosts, the remote vehicles read against the fleet.
#[derive(Debug, Clone)]
pub struct Checked {
    /// The faults, in time order.
    pub faults: Vec<Fault>,
    /// A fleet across hosts, its `--remote` read.
    pub remote: Option<RemoteOptions>,
}

impl Checked {
    /// Checks `opts` against `sc`: what `shoal run` refuses before it writes anything.
    pub fn new(sc: &Scenario, opts: &RunOptions) -> Result<Self> {
        if !(opts.time_scale.is_finite() && opts.time_scale > 0.0) {
            return Err(BadInput(format!(
                "--time-scale {}: must be a number > 0",
                opts.time_scale
            ))
            .into());
        }
        let mut faults = sc.faults.clone();
        faults.extend(opts.faults.iter().cloned());
        faults.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        crate::check::refuse_for_mode(sc, opts.mode, &faults)?;
        if !opts.misbehave.is_empty()
            && sc.placement == shoal_core::scenario::ControlPlacement::Vehicle
        {
            return Err(BadInput(
                "--misbehave: with the law on the vehicles a misbehaving process is not simulated yet"
                    .into(),
            )
            .into());
        }
        if let Some((who, _)) = opts.misbehave.iter().find(|(who, _)| match who {
            Target::Vehicle(id) => !(1..=sc.n() as u32).contains(id),
            Target::Coordinator => false,
        }) {
            return Err(BadInput(format!("--misbehave: {who} is not of the fleet")).into());
        }
        let mut remote = opts.remote.clone();
        if let Some(remote) = &mut remote {
            if opts.mode == Mode::InProcess {
                return Err(BadInput(
                    "--zenoh-listen: a fleet across hosts runs in --mode lockstep or realtime"
                        .into(),
                )
                .into());
            }
            if sc.placement == shoal_core::scenario::ControlPlacement::Vehicle {
                return Err(BadInput(format!(
                    "{}: `control.placement`: a law on the vehicles runs on one host so far \
                     (the bridge does not carry the medium board)",
                    sc.source.display()
                ))
                .into());
            }
            shoal_bridge::handshake::prepare_remote(remote, sc.n(), &faults, &opts.misbehave)?;
        }
        if opts.mode.is_multi_process() {
            // Before anything is written: a refused run root leaves no results directory.
            shoal_base::namespace::check_private_dir(&shoal_base::namespace::roots_dir())?;
            // The fleet's open files (the coordinator's 6 per vehicle), for every child.
            shoal_ipc::capacity::plan(sc.n())
                .map_err(|e| BadInput(format!("{}: `vehicles`: {e}", sc.source.display())))?;
        }
        if !opts.misbehave.is_empty() && opts.mode == Mode::InProcess {
            return Err(BadInput("--misbehave needs separate processes".into()).into());
        }
        Ok(Self { faults, remote })
    }
}
