//! The command line resolved once into the library's typed options: a run's scenario and
//! [`RunOptions`] from its [`RunArgs`] (faults and fixtures parsed against the scenario), a
//! joining host's [`JoinOptions`], a sweep's [`SweepOptions`].

use crate::args::{JoinArgs, RunArgs, SweepArgs};
use anyhow::Result;
use shoal::{
    Error, JoinOptions, LogFormat, Program, Programs, RemoteOptions, Restart, RunOptions, Scenario,
    SweepOptions,
};
use shoal_base::error::{seconds, BadInput};
use std::path::PathBuf;
use std::time::Duration;

/// Reads `--child-program ROLE=PATH` test fixtures (`vehicle`, `coordinator`).
fn programs(specs: &[String]) -> Result<Programs, BadInput> {
    specs
        .iter()
        .try_fold(Programs::this_executable(), |p, spec| {
            let bad = || {
                BadInput(format!(
                    "--child-program {spec}: expected vehicle=PATH or coordinator=PATH"
                ))
            };
            let (role, path) = spec.split_once('=').ok_or_else(bad)?;
            let program = match role {
                "vehicle" => Program::Vehicle,
                "coordinator" => Program::Coordinator,
                _ => return Err(bad()),
            };
            Ok(p.with_stand_in(program, PathBuf::from(path)))
        })
}

impl RunArgs {
    /// The scenario and the run's options.
    pub fn resolve(self, log_format: LogFormat) -> Result<(Scenario, RunOptions), Error> {
        let sc = Scenario::load(&self.scenario)?;
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("out").join(&sc.name));
        let mut o = RunOptions::new(out);
        for spec in &self.faults {
            o.faults.extend(
                shoal_core::faults::parse(spec, sc.n(), sc.duration_s)
                    .map_err(|e| Error::Input(format!("--fault: {e}")))?,
            );
        }
        o.misbehave = self
            .misbehave
            .iter()
            .map(|spec| shoal::parse_misbehave(spec, sc.n()))
            .collect::<Result<_, _>>()
            .map_err(|e| Error::Input(e.to_string()))?;
        o.programs = programs(&self.child_program).map_err(|e| Error::Input(e.to_string()))?;
        let restart = |policy| Restart {
            policy,
            max: self.max_restarts,
            backoff: Duration::from_millis(self.restart_backoff_ms),
        };
        o.restart_vehicles = restart(self.restart_vehicles);
        o.restart_coordinator = restart(self.restart_coordinator);
        o.remote = match (self.zenoh_listen, self.remote) {
            (Some(listen), Some(remote_spec)) => Some(RemoteOptions {
                listen,
                remote_spec,
                remote: Vec::new(),
                run_id: self.run_id,
                join_deadline: seconds(self.join_deadline_s, "--join-deadline-s")
                    .map_err(|e| Error::Input(e.to_string()))?,
                zenoh_config: self.zenoh_config,
            }),
            _ => None,
        };
        o.force = self.force;
        o.mode = self.mode;
        o.time_scale = self.time_scale;
        o.pin = self.pin;
        o.hang_deadline_ms = self.hang_deadline_ms;
        o.coordinator_deadline_ms = self.coordinator_deadline_ms;
        o.log_format = log_format;
        o.rt_priority = self.rt_priority;
        o.quiet = self.quiet;
        o.plots = !self.no_plots;
        o.replay_record = !self.no_replay_record;
        Ok((sc, o))
    }
}

impl JoinArgs {
    /// A joining host's options.
    pub fn resolve(self, log_format: LogFormat) -> Result<JoinOptions, BadInput> {
        Ok(JoinOptions {
            scenario: self.scenario,
            out: self.out,
            connect: self.zenoh_connect,
            vehicles: self.vehicles,
            run_id: self.run_id,
            deadline: seconds(self.deadline_s, "--deadline-s")?,
            pin: self.pin,
            force: self.force,
            programs: programs(&self.child_program)?,
            zenoh_config: self.zenoh_config,
            log_json: log_format == LogFormat::Json,
            resume: self.resume,
        })
    }
}

impl SweepArgs {
    /// The sweep file and the sweep's options (None: `merge` was asked for).
    pub fn resolve(self) -> Result<(PathBuf, SweepOptions), BadInput> {
        let (Some(sweep), Some(out)) = (self.sweep, self.out) else {
            return Err(BadInput(
                "shoal sweep: give a sweep file and --out DIR (see --help)".into(),
            ));
        };
        let mut o = SweepOptions::new(out);
        o.shard = self.shard;
        o.jobs = self.jobs;
        o.keep = self.keep_runs;
        Ok((sweep, o))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stand_in_program_names_its_role_and_an_unknown_role_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let fake = dir.path().join("fake");
        std::fs::write(&fake, "").unwrap();
        let p = programs(&[format!("vehicle={}", fake.display())]).unwrap();
        assert_eq!(p.path(Program::Vehicle).unwrap().path, fake);
        let e = programs(&["sonar=/bin/true".into()])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--child-program sonar=/bin/true:"), "{e}");
    }
}
