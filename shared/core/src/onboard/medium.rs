//! The water between the vehicles when each flies the formation law itself ([`Medium`]): who
//! hears whose state, and when, over the scenario's link and topology.
//!
//! - Ideal link: every vehicle hears every other's state of this step at once.
//! - `peer`: vehicle j's report, sent at the start of its slot, reaches each other vehicle i
//!   after the packet's length and the travel time over their range (level, between the
//!   modems' true positions), unless the pair's seeded draw loses it ([`LinkParams::peer`]),
//!   i is sending then (half duplex), or another packet is heard at i at the same time (both
//!   are lost).
//! - `relay`: the reports go to the coordinator, the surface node, as they do when it flies the
//!   law ([`Exchange`]: its ranges, draws, half duplex and overlaps); in slot 0 it rebroadcasts
//!   the newest state it holds of every vehicle, one packet each receiver hears whole or not at
//!   all ([`Exchange::broadcast_fates`]).
//!
//! What travels is told apart from what it carries, as it is between processes: a
//! transmission that reaches a vehicle is a [`Heard`] (who sent it, at which tick), and the
//! states it carries are the [`Posted`] copies of each vehicle's state put on the water, the
//! newest [`POSTED_KEPT`] per vehicle ([`Medium::posted`]; [`expand`]). A transmission is
//! taken in at the first control step at or after its whole arrival, at most
//! [`HEARD_PER_STEP`] per vehicle and step (the wire's room: later ones wait a step).

use crate::exchange::{Exchange, Sample};
use crate::formation::PacketCounts;
use crate::link::{overlaps, LinkParams, Topology};
use crate::scenario::Scenario;

/// Transmissions a vehicle takes in per control step, at most.
pub const HEARD_PER_STEP: usize = 4;
/// Copies of each vehicle's state on the water kept for the transmissions still travelling.
pub const POSTED_KEPT: usize = 2;

/// Who sent a transmission.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sender {
    /// Vehicle j's own report (`peer`), by index.
    Vehicle(usize),
    /// The surface node's rebroadcast of every vehicle's state (`relay`).
    Relay,
    /// The ideal link: every vehicle's state of this step.
    Everyone,
}

/// A transmission that reached vehicle `to`: sent by `by` at step `sent_k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heard {
    /// The receiver, by index.
    pub to: usize,
    /// Its sender.
    pub by: Sender,
    /// The step it was sent at.
    pub sent_k: u64,
}

/// A copy of a vehicle's state put on the water at step `sent_k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Posted {
    /// The step it was sent at.
    pub sent_k: u64,
    /// The state and its time.
    pub sample: Sample,
}

/// The newest copies of one vehicle's state on the water, newest first.
pub type PostedCopies = [Option<Posted>; POSTED_KEPT];

/// The states a transmission `heard` carries, (whose, state), from what each vehicle has on
/// the water (`posted(j)`): one for a vehicle's report, every other vehicle's for a
/// rebroadcast or the ideal link. A copy no longer kept is missing (never, while a frame is
/// longer than a packet's travel).
pub fn expand(
    heard: &Heard,
    n: usize,
    posted: impl Fn(usize) -> PostedCopies,
) -> impl Iterator<Item = (usize, Sample)> {
    let whose: Vec<usize> = match heard.by {
        Sender::Vehicle(j) => vec![j],
        Sender::Relay | Sender::Everyone => (0..n).filter(|&j| j != heard.to).collect(),
    };
    let sent_k = heard.sent_k;
    whose.into_iter().filter_map(move |j| {
        posted(j)
            .into_iter()
            .flatten()
            .find(|p| p.sent_k == sent_k)
            .map(|p| (j, p.sample))
    })
}

/// A transmission on its way: heard at `heard.to` over `[start_s, end_s)`.
#[derive(Debug, Clone, Copy)]
struct Wave {
    start_s: f64,
    end_s: f64,
    heard: Heard,
}

/// The medium of a fleet flying the law on its vehicles.
#[derive(Debug, Clone)]
pub struct Medium {
    link: Option<LinkParams>,
    /// The surface node's side of the exchange (`relay`).
    relay: Option<Exchange>,
    waves: Vec<Wave>,
    posted: Vec<PostedCopies>,
    /// `newest_s[to][from]`: the time of the newest state of `from` that reached `to` (0: the
    /// plan, which every vehicle holds from the start).
    newest_s: Vec<Vec<f64>>,
    /// Each vehicle's packets so far.
    counts: Vec<PacketCounts>,
    /// Which vehicles sent this step (the others' processes are gone).
    alive: Vec<bool>,
}

impl Medium {
    /// The medium of a scenario's fleet and link.
    pub fn of(sc: &Scenario) -> Self {
        let n = sc.n();
        let relay = sc
            .link
            .as_ref()
            .filter(|l| l.topology == Topology::Relay)
            .map(|_| Exchange::of(sc));
        Self {
            link: sc.link.clone(),
            relay,
            waves: Vec::new(),
            posted: vec![[None; POSTED_KEPT]; n],
            newest_s: vec![vec![0.0; n]; n],
            counts: vec![PacketCounts::default(); n],
            alive: vec![true; n],
        }
    }

    /// Each vehicle's packets so far, by index.
    pub fn counts(&self) -> &[PacketCounts] {
        &self.counts
    }

    /// The newest copies of vehicle j's state on the water.
    pub fn posted(&self, j: usize) -> PostedCopies {
        self.posted[j]
    }

    /// How old, at `t_s`, the oldest picture any other vehicle still flying holds of vehicle
    /// `j` is, s.
    pub fn oldest_age_s(&self, j: usize, t_s: f64) -> f64 {
        self.newest_s
            .iter()
            .enumerate()
            .filter(|(to, _)| *to != j && self.alive[*to])
            .map(|(_, row)| t_s - row[j])
            .fold(0.0, f64::max)
    }

    /// Control step k (time `t_s`): every vehicle's state as it would send it (`samples[i]`:
    /// its navigation's, with its true position for the ranges; `None`: the vehicle is silent,
    /// its process gone, and hears nothing either); returns the transmissions that reach a
    /// vehicle now, in a fixed order (their states: [`Medium::posted`]).
    pub fn step(&mut self, k: u64, t_s: f64, samples: &[Option<Sample>]) -> Vec<Heard> {
        self.alive = samples.iter().map(Option::is_some).collect();
        match self.link.clone() {
            None => {
                for (j, s) in samples.iter().enumerate() {
                    if let Some(s) = s {
                        self.post(j, k, *s);
                    }
                }
                let n = samples.len();
                for to in (0..n).filter(|&to| samples[to].is_some()) {
                    self.waves.push(Wave {
                        start_s: t_s,
                        end_s: t_s,
                        heard: Heard {
                            to,
                            by: Sender::Everyone,
                            sent_k: k,
                        },
                    });
                }
            }
            Some(link) if link.topology == Topology::Relay => self.relay(&link, k, t_s, samples),
            Some(link) => self.send_peer(&link, k, t_s, samples),
        }
        let heard = self.arrived(t_s);
        for h in &heard {
            self.counts[h.to].heard += 1;
            for (from, s) in expand(h, samples.len(), |j| self.posted[j]) {
                let newest = &mut self.newest_s[h.to][from];
                *newest = newest.max(s.t_s);
            }
        }
        heard
    }

    fn post(&mut self, j: usize, k: u64, sample: Sample) {
        let copies = &mut self.posted[j];
        copies.rotate_right(1);
        copies[0] = Some(Posted { sent_k: k, sample });
    }

    fn send_peer(&mut self, link: &LinkParams, k: u64, t_s: f64, samples: &[Option<Sample>]) {
        let c = link.sound_speed_mps;
        for (j, sj) in samples.iter().enumerate() {
            let Some(sj) = sj.filter(|_| link.uplink_at(j, k)) else {
                continue;
            };
            self.post(j, k, sj);
            self.counts[j].sent += 1;
            for (i, si) in samples.iter().enumerate() {
                let Some(si) = si.filter(|_| i != j) else {
                    continue;
                };
                let range = (sj.medium_m - si.medium_m).norm();
                let Some(travel) = link.peer(j, i, k, range) else {
                    self.counts[i].missed += 1;
                    continue;
                };
                let heard = (t_s + range / c, t_s + travel);
                // Half duplex: i hears nothing while it sends.
                if link.half_duplex && link.sending_s(i, heard.0).any(|s| overlaps(s, heard)) {
                    self.counts[i].missed += 1;
                    continue;
                }
                self.add(Wave {
                    start_s: heard.0,
                    end_s: heard.1,
                    heard: Heard {
                        to: i,
                        by: Sender::Vehicle(j),
                        sent_k: k,
                    },
                });
            }
        }
    }

    /// The surface node hears the reports as the coordinator would; at the frame's start it
    /// rebroadcasts the newest state it holds of each vehicle.
    fn relay(&mut self, link: &LinkParams, k: u64, t_s: f64, samples: &[Option<Sample>]) {
        let Some(relay) = self.relay.as_mut() else {
            return;
        };
        for (i, s) in samples.iter().enumerate() {
            let Some(s) = s else { continue };
            if link.uplink_at(i, k) {
                self.counts[i].sent += 1;
            }
            relay.uplink(k, i, *s);
        }
        relay.arrive(t_s);
        if !link.downlink_at(k) {
            return;
        }
        let held: Vec<Option<Sample>> = (0..samples.len()).map(|j| relay.sample(j)).collect();
        let fates = relay.broadcast_fates(k, t_s);
        for (j, s) in held.into_iter().enumerate() {
            if let Some(s) = s {
                self.post(j, k, s);
            }
        }
        for (to, fate) in fates.into_iter().enumerate() {
            if !self.alive[to] {
                continue;
            }
            if fate.is_none() {
                self.counts[to].missed += 1;
            }
            if let Some((start_s, end_s)) = fate {
                let heard = Heard {
                    to,
                    by: Sender::Relay,
                    sent_k: k,
                };
                self.waves.push(Wave {
                    start_s,
                    end_s,
                    heard,
                });
            }
        }
    }

    /// Puts a packet on its way unless another transmission is heard at its receiver at the
    /// same time, in which case both are lost.
    fn add(&mut self, wave: Wave) {
        let before = self.waves.len();
        self.waves.retain(|o| {
            o.heard.to != wave.heard.to
                || !overlaps((o.start_s, o.end_s), (wave.start_s, wave.end_s))
        });
        let collided = before - self.waves.len();
        if collided == 0 {
            self.waves.push(wave);
        } else {
            self.counts[wave.heard.to].missed += collided as u64 + 1;
        }
    }

    /// Takes out what has arrived whole by `t_s`, in the order it was sent, at most
    /// [`HEARD_PER_STEP`] per receiver.
    fn arrived(&mut self, t_s: f64) -> Vec<Heard> {
        let mut out: Vec<Heard> = Vec::new();
        self.waves.retain(|w| {
            let taken = out.iter().filter(|h| h.to == w.heard.to).count();
            let done = w.end_s <= t_s + 1e-9 && taken < HEARD_PER_STEP;
            if done {
                out.push(w.heard);
            }
            !done
        });
        out.sort_by_key(|h| h.to);
        out
    }
}
