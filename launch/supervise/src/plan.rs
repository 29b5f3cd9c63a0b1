//! What the supervisor is to do besides watching: the faults still to inject (in simulation
//! time) and the restarts the policy asks for (with their backoff, in wall time). Pure
//! bookkeeping with the clock passed in; the fleet carries the decisions out.

use shoal_core::faults::{Action, Fault, Target};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// A restart's backoff doubles at most this many times.
const MAX_DOUBLINGS: u32 = 5;

/// When to restart a role's process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never.
    Never,
    /// When it exits unsuccessfully (crash, signal), up to `--max-restarts` times with
    /// exponential backoff.
    OnFailure,
}

use shoal_base::choice::Choice;

impl Choice for RestartPolicy {
    const ALL: &'static [Self] = &[RestartPolicy::Never, RestartPolicy::OnFailure];

    fn name(self) -> &'static str {
        match self {
            RestartPolicy::Never => "never",
            RestartPolicy::OnFailure => "on-failure",
        }
    }

    fn about(self) -> &'static str {
        match self {
            RestartPolicy::Never => "never",
            RestartPolicy::OnFailure => {
                "when it exits unsuccessfully (crash, signal), up to --max-restarts times with \
                 exponential backoff"
            }
        }
    }
}

impl std::fmt::Display for RestartPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Restart settings of one role.
#[derive(Debug, Clone, Copy)]
pub struct Restart {
    /// The policy.
    pub policy: RestartPolicy,
    /// At most this many restarts per process (vehicle id, or the coordinator).
    pub max: u32,
    /// First backoff; doubled at each restart of the same process.
    pub backoff: Duration,
}

/// What the policy says of a failed process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnFailure {
    /// Nothing to do: restarts are off, or one is already pending.
    Nothing,
    /// A restart is scheduled at this instant.
    RestartAt(Instant),
    /// It has had all its restarts (this many).
    LimitReached(u32),
}

/// Faults still to inject and restarts to make.
#[derive(Debug)]
pub struct Plan {
    /// Faults, in time order.
    faults: Vec<Fault>,
    /// Vehicles' restart settings.
    vehicles: Restart,
    /// The coordinator's restart settings.
    coordinator: Restart,
    incarnations: HashMap<Target, u32>,
    restarts: HashMap<Target, u32>,
    pending: Vec<(Instant, Target)>,
    /// Lockstep: the fleet's time is the coordinator's (see [`Plan::lockstep`]).
    lockstep: Option<Duration>,
    /// Realtime: the fleet's t0 and its time scale (simulated s per wall s).
    realtime: Option<(Instant, f64)>,
    /// The end of a frozen coordinator's stop window, due at this wall instant.
    thaw: Option<(Instant, Fault)>,
    /// The coordinator runs on another host (`shoal join`): this fleet's run is over when its
    /// vehicles are, never because no coordinator runs here.
    elsewhere: bool,
}

impl Plan {
    /// A plan for `faults` (any order) and the two roles' restart settings.
    pub fn new(mut faults: Vec<Fault>, vehicles: Restart, coordinator: Restart) -> Self {
        faults.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        Self {
            faults,
            vehicles,
            coordinator,
            incarnations: HashMap::new(),
            restarts: HashMap::new(),
            pending: Vec::new(),
            lockstep: None,
            realtime: None,
            thaw: None,
            elsewhere: false,
        }
    }

    /// The fleet of a joining host, whose coordinator runs on another host.
    pub fn coordinator_elsewhere(mut self) -> Self {
        self.elsewhere = true;
        self
    }

    /// A realtime run started at wall instant `t0` at `time_scale` simulated seconds per
    /// wall second: simulated time is the clock's, so a frozen coordinator (which reports
    /// nothing) is thawed at its window's end by the clock.
    pub fn realtime(mut self, t0: Instant, time_scale: f64) -> Self {
        self.realtime = Some((t0, time_scale));
        self
    }

    /// A lockstep run: while its coordinator is frozen or dead no simulated time passes, so
    /// the fault that ends its absence cannot wait for a report of its time. A frozen
    /// coordinator is thawed `frozen_for` (wall) after its stop — long enough for the
    /// vehicles to notice — and a dead one is restarted at once by its `restart` fault; in
    /// simulated time both meet the fleet at their fault's tick.
    pub fn lockstep(mut self, frozen_for: Duration) -> Self {
        self.lockstep = Some(frozen_for);
        self
    }

    /// True for a lockstep run.
    pub fn is_lockstep(&self) -> bool {
        self.lockstep.is_some()
    }

    /// The coordinator was just frozen by a fault: its stop window's end (taken out of the
    /// faults) is due, in lockstep, `frozen_for` from `now`; in realtime, when the clock
    /// reaches its time.
    pub fn coordinator_frozen(&mut self, now: Instant) {
        let due = match (self.lockstep, self.realtime) {
            (Some(frozen_for), _) => now + frozen_for,
            (None, Some((t0, scale))) => {
                let Some(thaw) = self.first(Action::Continue, Target::Coordinator) else {
                    return;
                };
                t0 + Duration::from_secs_f64((thaw.t_s / scale).max(0.0))
            }
            (None, None) => return,
        };
        if let Some(thaw) = self.take_first(Action::Continue, Target::Coordinator) {
            self.thaw = Some((due, thaw));
        }
    }

    /// The end of a frozen coordinator's stop window, if due at `now` (taken).
    pub fn take_due_thaw(&mut self, now: Instant) -> Option<Fault> {
        match self.thaw {
            Some((at, f)) if at <= now => {
                self.thaw = None;
                Some(f)
            }
            _ => None,
        }
    }

    /// Lockstep: the coordinator died; the first `restart` of it still to come (taken), to
    /// be injected now.
    pub fn coordinator_died(&mut self) -> Option<Fault> {
        self.lockstep?;
        self.take_first(Action::Restart, Target::Coordinator)
    }

    /// True if the coordinator will be back: a restart or a thaw is scheduled, or a restart
    /// fault is still to come.
    pub fn coordinator_returns(&self) -> bool {
        self.elsewhere
            || self.is_pending(Target::Coordinator)
            || self.thaw.is_some()
            || self
                .faults
                .iter()
                .any(|f| f.target == Target::Coordinator && f.action == Action::Restart)
    }

    fn first(&self, action: Action, target: Target) -> Option<&Fault> {
        self.faults
            .iter()
            .find(|f| f.action == action && f.target == target)
    }

    fn take_first(&mut self, action: Action, target: Target) -> Option<Fault> {
        let i = self
            .faults
            .iter()
            .position(|f| f.action == action && f.target == target)?;
        Some(self.faults.remove(i))
    }

    /// The faults due by simulation time `t_s` (taken: each is handed out once), in order.
    pub fn take_due_faults(&mut self, t_s: f64) -> Vec<Fault> {
        let due = self.faults.partition_point(|f| f.t_s <= t_s + 1e-9);
        self.faults.drain(..due).collect()
    }

    /// The faults not injected yet, in time order (a restarted coordinator reports their
    /// times and waits for the vehicles they bring back).
    pub fn remaining_faults(&self) -> &[Fault] {
        &self.faults
    }

    /// The incarnation of `who`'s next process (1 for its first restart).
    pub fn next_incarnation(&mut self, who: Target) -> u32 {
        let n = self.incarnations.entry(who).or_insert(0);
        *n += 1;
        *n
    }

    /// `who`'s process failed at `now`: schedule its restart as the policy says.
    pub fn on_failure(&mut self, who: Target, now: Instant) -> OnFailure {
        let r = match who {
            Target::Coordinator => self.coordinator,
            Target::Vehicle(_) => self.vehicles,
        };
        if r.policy == RestartPolicy::Never || self.is_pending(who) {
            return OnFailure::Nothing;
        }
        let done = self.restarts.entry(who).or_insert(0);
        if *done >= r.max {
            return OnFailure::LimitReached(*done);
        }
        // Doubled per restart, to at most 32 times the first: a process killed for the tenth
        // time is not kept down for a minute.
        let at = now + r.backoff * 2u32.saturating_pow((*done).min(MAX_DOUBLINGS));
        *done += 1;
        self.pending.push((at, who));
        OnFailure::RestartAt(at)
    }

    fn is_pending(&self, who: Target) -> bool {
        self.pending.iter().any(|(_, p)| *p == who)
    }

    /// True while a restart is scheduled and not yet taken.
    pub fn restart_pending(&self) -> bool {
        !self.pending.is_empty()
    }

    /// The restarts due at `now` (taken), in the order they were scheduled.
    pub fn take_due_restarts(&mut self, now: Instant) -> Vec<Target> {
        let (due, later): (Vec<_>, Vec<_>) = self.pending.drain(..).partition(|(t, _)| *t <= now);
        self.pending = later;
        due.into_iter().map(|(_, who)| who).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on_failure(max: u32) -> Restart {
        Restart {
            policy: RestartPolicy::OnFailure,
            max,
            backoff: Duration::from_millis(100),
        }
    }

    const NEVER: Restart = Restart {
        policy: RestartPolicy::Never,
        max: 3,
        backoff: Duration::from_millis(100),
    };

    fn fault(t_s: f64, action: Action, target: Target) -> Fault {
        Fault {
            t_s,
            action,
            target,
        }
    }

    #[test]
    fn faults_are_handed_out_once_in_time_order_when_their_time_comes() {
        let v3 = Target::Vehicle(3);
        let mut plan = Plan::new(
            vec![
                fault(90.0, Action::Restart, v3),
                fault(60.0, Action::Kill, v3),
                fault(60.0 + 1e-12, Action::Stop, Target::Vehicle(2)),
            ],
            NEVER,
            NEVER,
        );
        assert!(plan.take_due_faults(59.99).is_empty());
        let due = plan.take_due_faults(60.0);
        assert_eq!(
            due.iter().map(|f| f.action).collect::<Vec<_>>(),
            [Action::Kill, Action::Stop],
            "within 1e-9 s of the report is due"
        );
        assert!(plan.take_due_faults(60.0).is_empty(), "handed out once");
        assert_eq!(
            plan.remaining_faults()
                .iter()
                .map(|f| f.t_s)
                .collect::<Vec<_>>(),
            [90.0]
        );
        assert_eq!(plan.take_due_faults(1e9)[0].action, Action::Restart);
    }

    #[test]
    fn the_backoff_stops_doubling_at_32_times_the_first() {
        let mut plan = Plan::new(Vec::new(), on_failure(100), NEVER);
        let v = Target::Vehicle(1);
        let t0 = Instant::now();
        let waits: Vec<u128> = (0..8)
            .map(|_| {
                let OnFailure::RestartAt(at) = plan.on_failure(v, t0) else {
                    panic!("a restart is due")
                };
                plan.take_due_restarts(at);
                (at - t0).as_millis()
            })
            .collect();
        assert_eq!(waits, [100, 200, 400, 800, 1600, 3200, 3200, 3200]);
    }

    #[test]
    fn restarts_back_off_doubling_up_to_the_limit_per_process() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut plan = Plan::new(Vec::new(), on_failure(2), NEVER);
        let v1 = Target::Vehicle(1);
        assert_eq!(plan.on_failure(v1, t0), OnFailure::RestartAt(t0 + ms(100)));
        // A second failure report before the restart: nothing more to schedule.
        assert_eq!(plan.on_failure(v1, t0), OnFailure::Nothing);
        assert!(plan.take_due_restarts(t0 + ms(99)).is_empty());
        assert_eq!(plan.take_due_restarts(t0 + ms(100)), [v1]);
        assert!(!plan.restart_pending());
        assert_eq!(plan.next_incarnation(v1), 1);
        let t1 = t0 + ms(500);
        assert_eq!(plan.on_failure(v1, t1), OnFailure::RestartAt(t1 + ms(200)));
        assert_eq!(plan.take_due_restarts(t1 + ms(200)), [v1]);
        assert_eq!(plan.next_incarnation(v1), 2);
        assert_eq!(plan.on_failure(v1, t1), OnFailure::LimitReached(2));
        // Each vehicle has its own count; the coordinator has its own policy.
        assert!(matches!(
            plan.on_failure(Target::Vehicle(2), t1),
            OnFailure::RestartAt(_)
        ));
        assert_eq!(plan.on_failure(Target::Coordinator, t1), OnFailure::Nothing);
        assert_eq!(plan.next_incarnation(Target::Coordinator), 1);
    }

    #[test]
    fn in_lockstep_a_frozen_coordinator_is_thawed_after_its_wall_delay_and_a_dead_one_restarted_now(
    ) {
        let c = Target::Coordinator;
        let faults = vec![
            fault(40.0, Action::Stop, c),
            fault(45.0, Action::Continue, c),
            fault(60.0, Action::Kill, c),
            fault(70.0, Action::Restart, c),
        ];
        let mut plan = Plan::new(faults, NEVER, NEVER).lockstep(Duration::from_millis(1500));
        let t0 = Instant::now();
        assert_eq!(plan.take_due_faults(40.0).len(), 1);
        plan.coordinator_frozen(t0);
        assert!(plan.coordinator_returns());
        assert_eq!(plan.take_due_thaw(t0 + Duration::from_millis(1400)), None);
        let thaw = plan
            .take_due_thaw(t0 + Duration::from_millis(1500))
            .unwrap();
        assert_eq!((thaw.t_s, thaw.action), (45.0, Action::Continue));
        assert_eq!(
            plan.take_due_faults(60.0).len(),
            1,
            "the continue is not handed out again"
        );
        let restart = plan.coordinator_died().unwrap();
        assert_eq!((restart.t_s, restart.action), (70.0, Action::Restart));
        assert!(
            !plan.coordinator_returns(),
            "nothing brings it back a second time"
        );
        assert!(plan.take_due_faults(1e9).is_empty());
    }

    #[test]
    fn in_realtime_a_frozen_coordinator_is_thawed_when_the_clock_reaches_its_window_end() {
        let c = Target::Coordinator;
        let faults = vec![
            fault(30.0, Action::Stop, c),
            fault(31.0, Action::Continue, c),
        ];
        let t0 = Instant::now();
        // At 10x, simulated 31 s is 3.1 s of wall time after t0.
        let mut plan = Plan::new(faults, NEVER, NEVER).realtime(t0, 10.0);
        assert_eq!(plan.take_due_faults(30.0).len(), 1);
        plan.coordinator_frozen(t0 + Duration::from_secs(3));
        assert_eq!(plan.take_due_thaw(t0 + Duration::from_millis(3099)), None);
        let thaw = plan
            .take_due_thaw(t0 + Duration::from_millis(3100))
            .unwrap();
        assert_eq!((thaw.t_s, thaw.action), (31.0, Action::Continue));
        assert!(plan.take_due_faults(1e9).is_empty(), "handed out once");
    }

    #[test]
    fn in_realtime_the_coordinators_faults_wait_for_their_time() {
        let c = Target::Coordinator;
        let faults = vec![
            fault(60.0, Action::Kill, c),
            fault(70.0, Action::Restart, c),
        ];
        let mut plan = Plan::new(faults, NEVER, NEVER);
        assert_eq!(plan.coordinator_died(), None);
        assert!(plan.coordinator_returns());
        assert_eq!(plan.take_due_faults(70.0).len(), 2);
    }
}
