//! The whole closed loop in one process, tick by tick: the reference against which the
//! multi-process lockstep mode is checked byte for byte. At a control step k (t = k dt, every
//! `control_steps` steps) the coordinator step reads every vehicle's state at t; at every step
//! each vehicle turns its latest command into inputs, logs its row, and integrates to t + dt.
//! With the law on the vehicles (`placement = "vehicle"`) the control step is instead the
//! medium's ([`crate::onboard::medium`]) and every vehicle's own decision from its picture
//! ([`crate::onboard::picture`]). No clocks, no I/O besides the two row sinks.

use crate::exchange::{Exchange, Sample};
use crate::formation::FormationStep;
use crate::law::{FormationLaw, Knowledge, LawError, Orders};
use crate::model::VehicleState;
use crate::onboard::medium::Medium;
use crate::onboard::picture::Picture;
use crate::record;
use crate::scenario::{ControlPlacement, Scenario};
use crate::vehicle::VehicleCore;
use nalgebra::Vector2;

/// Why a run stopped early.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A vehicle's state became NaN or infinite (unstable gains, dt too large, ...).
    #[error("vehicle {vehicle_id}: state became non-finite at t = {t_s} s (unstable gains or dt too large?)")]
    NonFinite {
        /// Which vehicle.
        vehicle_id: u32,
        /// When.
        t_s: f64,
    },
    /// A row sink failed.
    #[error("writing results: {0}")]
    Sink(#[from] std::io::Error),
    /// The formation law failed (it raised, or returned what no vehicle can be sent).
    #[error(transparent)]
    Law(#[from] LawError),
}

/// Receives the rows of a run as they are produced.
pub trait RowSink {
    /// A chunk of `trajectory.csv` rows (the header is written first, once).
    fn trajectory(&mut self, text: &str) -> std::io::Result<()>;
    /// A chunk of `formation.csv` rows.
    fn formation(&mut self, text: &str) -> std::io::Result<()>;
}

/// What sees a run as it goes: [`simulate`] calls it at each coordinator step and for each
/// vehicle's row, and the two users ([`run_in_process`], which formats the rows, and
/// [`crate::metrics::RunMetrics`], which keeps only figures) do with them what they need.
pub trait SimObserver {
    /// The coordinator's step at step `k` (time `t_s`), as recorded.
    fn control(&mut self, k: u64, t_s: f64, step: &FormationStep) -> std::io::Result<()>;
    /// One vehicle's row at step `k`.
    fn row(&mut self, k: u64, row: &record::TrajectoryRecord) -> std::io::Result<()>;
    /// Step `k` is over (every vehicle's row seen).
    fn end_of_step(&mut self, _k: u64) -> std::io::Result<()> {
        Ok(())
    }
}

/// The closed loop of a scenario in one process, tick by tick, shown to `obs`, under the
/// scenario's formation law: `laws` holds its instances, as [`crate::law::Laws::build_all`]
/// builds them (one on the coordinator, or one per vehicle with `placement = "vehicle"`,
/// [`crate::onboard`]: each vehicle decides from its own picture, heard over the medium).
pub fn simulate(
    sc: &Scenario,
    laws: &mut [Box<dyn FormationLaw>],
    obs: &mut dyn SimObserver,
) -> Result<(), SimError> {
    match (sc.placement, laws) {
        (ControlPlacement::Vehicle, laws) => simulate_onboard(sc, laws, obs),
        (ControlPlacement::Coordinator, [law]) => simulate_central(sc, law.as_mut(), obs),
        (ControlPlacement::Coordinator, laws) => Err(SimError::Law(LawError::new(
            &sc.config.control.law,
            0.0,
            format!("{} law instances for the coordinator's one", laws.len()),
        ))),
    }
}

fn simulate_central(
    sc: &Scenario,
    law: &mut dyn FormationLaw,
    obs: &mut dyn SimObserver,
) -> Result<(), SimError> {
    let mut vehicles: Vec<VehicleCore> = sc.vehicles.iter().map(VehicleCore::new).collect();
    let n = sc.n();
    let mut exchange = Exchange::of(sc);
    let mut known = Known::new(sc);
    let mut orders = Orders::default();
    // The coordinator runs at the control steps; the vehicles hold what reached them between
    // (`None`: nothing yet, they hold safe inputs).
    let mut held: Vec<Option<Vector2<f64>>> = vec![None; n];
    for k in 0..=sc.steps {
        let t_s = sc.time_s(k);
        if sc.is_control_step(k) {
            for (i, v) in vehicles.iter().enumerate() {
                let sample = Sample {
                    state: v.measured(k),
                    t_s,
                    medium_m: v.state.position_m(),
                };
                exchange.uplink(k, i, sample);
            }
            exchange.arrive(t_s);
            known.read(sc, &exchange, t_s);
            let mut step = sc.formation.step(t_s, &known.positions, &known.velocities);
            if sc.link.is_some() {
                step.ages_s.clone_from(&known.ages_s);
            }
            obs.control(k, t_s, &step)?;
            let know = known.knowledge(sc, t_s, &step);
            orders.clear();
            law.step(&know, &mut orders)?;
            orders.check(&sc.config.control.law, &know)?;
            if let Some(cfg) = &sc.barrier {
                // One process flies every vehicle: nobody is out of the law's hands.
                orders.keep_clear(cfg, &know, &[]);
            }
            let sent: Vec<_> = orders.commands_mps2.iter().map(|&u| Some(u)).collect();
            let meant: Vec<_> = orders.particle_mps2.iter().map(|&u| Some(u)).collect();
            held = exchange.downlink(k, t_s, &sent, &meant);
        }
        step_vehicles(sc, &mut vehicles, &held, k, obs)?;
    }
    Ok(())
}

/// The closed loop of a scenario with the law on every vehicle, in one process, shown to
/// `obs`: `laws[i]` is vehicle i's own instance of the scenario's law.
fn simulate_onboard(
    sc: &Scenario,
    laws: &mut [Box<dyn FormationLaw>],
    obs: &mut dyn SimObserver,
) -> Result<(), SimError> {
    let n = sc.n();
    if laws.len() != n {
        return Err(SimError::Law(LawError::new(
            &sc.config.control.law,
            0.0,
            format!("{} law instances for {n} vehicles", laws.len()),
        )));
    }
    let mut vehicles: Vec<VehicleCore> = sc.vehicles.iter().map(VehicleCore::new).collect();
    let mut medium = Medium::of(sc);
    let mut pictures: Vec<Picture> = (0..n).map(|i| Picture::new(sc, i)).collect();
    let mut orders = Orders::default();
    let mut held: Vec<Option<Vector2<f64>>> = vec![None; n];
    for k in 0..=sc.steps {
        let t_s = sc.time_s(k);
        if sc.is_control_step(k) {
            let samples: Vec<Sample> = vehicles
                .iter()
                .map(|v| Sample {
                    state: v.measured(k),
                    t_s,
                    medium_m: v.state.position_m(),
                })
                .collect();
            // One process flies every vehicle: none falls silent.
            let sending: Vec<Option<Sample>> = samples.iter().copied().map(Some).collect();
            for h in medium.step(k, t_s, &sending) {
                pictures[h.to].hear_all(&h, |j| medium.posted(j));
            }
            let positions: Vec<_> = samples.iter().map(|s| s.medium_m).collect();
            let mut step = crate::onboard::true_figures(&sc.formation, t_s, &positions);
            if sc.link.is_some() {
                step.ages_s = (0..n).map(|j| medium.oldest_age_s(j, t_s)).collect();
                step.packets = medium.counts().to_vec();
            }
            obs.control(k, t_s, &step)?;
            for (i, (picture, law)) in pictures.iter_mut().zip(laws.iter_mut()).enumerate() {
                let u = picture.decide(sc, law.as_mut(), samples[i].state, t_s, &mut orders)?;
                held[i] = Some(u);
            }
        }
        step_vehicles(sc, &mut vehicles, &held, k, obs)?;
    }
    Ok(())
}

/// Step k of every vehicle: each turns what it holds into inputs (`None`: nothing yet, it
/// holds safe inputs), logs its row, and integrates to step k + 1.
pub(crate) fn step_vehicles(
    sc: &Scenario,
    vehicles: &mut [VehicleCore],
    held: &[Option<Vector2<f64>>],
    k: u64,
    obs: &mut dyn SimObserver,
) -> Result<(), SimError> {
    let t_s = sc.time_s(k);
    for (v, order) in vehicles.iter_mut().zip(held) {
        v.sense_current(k);
        let (out, command) = match *order {
            Some(u) => (v.control(u), u),
            None => (v.hold(), Vector2::zeros()),
        };
        obs.row(k, &v.record(t_s, &out, command))?;
        if k < sc.steps {
            v.advance(&out.inputs, sc.dt_s);
            if !v.state.is_finite() {
                obs.end_of_step(k)?;
                return Err(SimError::NonFinite {
                    vehicle_id: v.vehicle_id,
                    t_s: sc.time_s(k + 1),
                });
            }
        }
    }
    obs.end_of_step(k).map_err(SimError::from)
}

/// What the in-process coordinator knows of the whole fleet at a control step (every vehicle
/// flies: faults need separate processes).
struct Known {
    members: Vec<usize>,
    initial: Vec<VehicleState>,
    states: Vec<VehicleState>,
    ages_s: Vec<f64>,
    positions: Vec<Vector2<f64>>,
    velocities: Vec<Vector2<f64>>,
}

impl Known {
    fn new(sc: &Scenario) -> Self {
        let n = sc.n();
        Self {
            members: (0..n).collect(),
            initial: sc.vehicles.iter().map(|v| v.initial).collect(),
            states: Vec::with_capacity(n),
            ages_s: Vec::with_capacity(n),
            positions: Vec::with_capacity(n),
            velocities: Vec::with_capacity(n),
        }
    }

    /// Over the ideal link the states of this tick; else a sample each (at worst the plan).
    fn read(&mut self, sc: &Scenario, exchange: &Exchange, t_s: f64) {
        self.states.clear();
        self.positions.clear();
        self.velocities.clear();
        self.ages_s.clear();
        for (i, planned) in self.initial.iter().enumerate() {
            let s = exchange.view(i, t_s).unwrap_or(*planned);
            self.positions.push(s.position_m());
            self.velocities.push(s.world_velocity_mps());
            self.states.push(s);
            self.ages_s.push(if sc.link.is_some() {
                exchange.age_s(i, t_s)
            } else {
                0.0
            });
        }
    }

    fn knowledge<'a>(
        &'a self,
        sc: &'a Scenario,
        t_s: f64,
        step: &'a FormationStep,
    ) -> Knowledge<'a> {
        Knowledge {
            t_s,
            period_s: sc.control_period_s(),
            members: &self.members,
            states: &self.states,
            ages_s: &self.ages_s,
            positions_m: &self.positions,
            velocities_mps: &self.velocities,
            steer_positions_m: &self.positions,
            steer_velocities_mps: &self.velocities,
            formation: &sc.formation,
            measured: step,
            slots_m: &sc.slots_m,
        }
    }
}

/// Formats a run's rows into a [`RowSink`].
struct Formatter<'a> {
    sink: &'a mut dyn RowSink,
    on_step: &'a mut dyn FnMut(u64, &FormationStep),
    columns: record::TrajectoryColumns,
    n: usize,
    traj: String,
    form: String,
}

impl Formatter<'_> {
    fn flush(&mut self) -> std::io::Result<()> {
        self.sink.trajectory(&self.traj)?;
        self.traj.clear();
        self.sink.formation(&self.form)?;
        self.form.clear();
        Ok(())
    }
}

impl SimObserver for Formatter<'_> {
    fn control(&mut self, k: u64, t_s: f64, step: &FormationStep) -> std::io::Result<()> {
        record::push_formation_row(&mut self.form, t_s, step, self.n);
        (self.on_step)(k, step);
        Ok(())
    }

    fn row(&mut self, _k: u64, row: &record::TrajectoryRecord) -> std::io::Result<()> {
        record::push_trajectory_row(&mut self.traj, row, self.columns);
        Ok(())
    }

    fn end_of_step(&mut self, _k: u64) -> std::io::Result<()> {
        if self.traj.len() > 1 << 16 {
            self.flush()?;
        }
        Ok(())
    }
}

/// Runs the scenario in one process under its law's instances `laws` (see [`simulate`]),
/// writing its rows to `sink`. `on_step(k, step)` sees every control step (progress).
pub fn run_in_process(
    sc: &Scenario,
    laws: &mut [Box<dyn FormationLaw>],
    sink: &mut dyn RowSink,
    on_step: &mut dyn FnMut(u64, &FormationStep),
) -> Result<(), SimError> {
    let columns = sc.trajectory_columns();
    sink.trajectory(&columns.header())?;
    sink.formation(&sc.formation_header())?;
    let mut f = Formatter {
        sink,
        on_step,
        columns,
        n: sc.n(),
        traj: String::with_capacity(1 << 16),
        form: String::with_capacity(1 << 14),
    };
    let result = simulate(sc, laws, &mut f);
    // The rows up to a failure are kept (they say where it went wrong).
    f.flush()?;
    result
}
