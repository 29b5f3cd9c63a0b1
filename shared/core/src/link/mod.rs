//! The link between the vehicles and the coordinator: the `[link]` table of a scenario
//! ([`LinkConfig`]), resolved against its preset to [`LinkParams`], and the pure functions of
//! an acoustic channel the exchange ([`crate::exchange`]) is made of: the time-division
//! schedule, the propagation delay, the loss (a law of the range, or the packet error rate of
//! the signal-to-noise ratio, [`channel`], with Gilbert-Elliott bursts), half-duplex and
//! overlap collisions.
//!
//! The schedule is a frame of `1 + L` slots, L the vehicles on the acoustic link: slot 0 is the
//! coordinator's broadcast of every vehicle's command, slot `1 + j` the state report of the
//! j-th linked vehicle (by id). A vehicle's state reaches the coordinator once per frame, at
//! best: `(1 + L) slot_s` apart. A packet sent at `t` arrives whole at `t + packet_s +
//! range / c`; it is lost with probability [`LinkParams::loss_probability`] (a seeded draw), or,
//! half duplex, when it arrives while its receiver is sending, or when it overlaps another
//! packet at its receiver (the exchange checks that). A packet must hold its preamble and its
//! bits: `packet_s >= preamble_s + bits / bit_rate`, refused otherwise.
//!
//! A coordinator on one of the vehicles (`coordinator = { vehicle = ID }`) talks to that vehicle
//! on board (no delay, no loss, no slot); ranges are taken from the host's position.
//!
//! Ranges are slant ranges between where the modems are (the vehicles' true positions, at
//! `vehicle_depth_m` below a surface coordinator), not where the vehicles think they are.

pub mod channel;
mod figures;

use crate::current::uniform;
use channel::{Burst, Modulation, SnrChannel};
pub use figures::LossModel;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Which link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkPreset {
    /// Every state and command arrives in the tick it is sent (the paper's, and the default).
    #[default]
    Ideal,
    /// An acoustic modem: 4 s slots of 3 s packets, c = 1500 m/s, 5 % loss within 1000 m
    /// rising to 100 % at 2000 m, half duplex (WHOI Micro-Modem class figures,
    /// docs/models.md).
    AcousticModem,
    /// A WHOI Micro-Modem class modem with its loss from the signal-to-noise ratio: 25 kHz,
    /// PSK at 500 bit/s in 5 kHz, 185 dB source level, 4 s slots of 3 s packets
    /// (docs/models.md gives each figure's source).
    MicroModem,
    /// A short-range high-rate modem, loss from the SNR: 150 kHz, PSK at 32 kbit/s in 40 kHz,
    /// 175 dB, 0.2 s slots of 0.05 s packets: about a kilometre (docs/models.md).
    ShortRange,
}

/// Who hears whose packets: what a vehicle-side formation law (`[control] placement =
/// "vehicle"`) learns of the others, and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Topology {
    /// Reports go to the coordinator, which broadcasts commands in slot 0 (the coordinator
    /// flies the law). The default.
    #[default]
    Star,
    /// Every vehicle's report in its slot is heard by the other vehicles, each over its own
    /// range, travel time, loss draw and half duplex; the coordinator's slot is silent.
    Peer,
    /// Reports go to the coordinator (the surface node), which rebroadcasts in slot 0 the
    /// newest state it holds of every vehicle.
    Relay,
}

/// Where the coordinator sits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum CoordinatorSite {
    /// On a surface vessel holding station at this world position, m.
    SurfaceM([f64; 2]),
    /// On board this vehicle (by id).
    Vehicle(u32),
}

impl Default for CoordinatorSite {
    fn default() -> Self {
        Self::SurfaceM([0.0, 0.0])
    }
}

/// The `[link]` table: a preset, and any of its figures overridden (only for a link that is not
/// `ideal`). Each field's default is the preset's.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// `ideal` (default), `acoustic-modem`, `micro-modem` or `short-range`.
    pub preset: LinkPreset,
    /// Speed of sound c, m/s (1500).
    pub sound_speed_mps: Option<f64>,
    /// Length of one time-division slot, s (4); a multiple of the control period.
    pub slot_s: Option<f64>,
    /// Duration of one packet's signal, s (3); at most `slot_s`.
    pub packet_s: Option<f64>,
    /// Loss probability of a packet within `nominal_range_m` (0.05).
    pub loss_within_range: Option<f64>,
    /// Range up to which the loss is `loss_within_range`, m (1000).
    pub nominal_range_m: Option<f64>,
    /// Range at which the loss reaches 1 (linearly from the nominal range), m (2000).
    pub max_range_m: Option<f64>,
    /// A modem cannot hear while it sends (true).
    pub half_duplex: Option<bool>,
    /// A vehicle whose newest command is older than this holds (safe inputs), s (3 frames).
    pub command_timeout_s: Option<f64>,
    /// Where the coordinator is: `{ surface_m = [x, y] }` (default [0, 0]) or `{ vehicle = ID }`.
    pub coordinator: CoordinatorSite,
    /// `range` (the loss of `loss_within_range`, `nominal_range_m`, `max_range_m`) or `snr`
    /// (the packet error rate of the signal-to-noise ratio). Default: the preset's.
    pub loss_model: Option<LossModel>,
    /// Source level, dB re 1 uPa at 1 m (185; short-range 175).
    pub source_level_db: Option<f64>,
    /// Carrier frequency, kHz (25; short-range 150).
    pub frequency_khz: Option<f64>,
    /// Signal bandwidth, kHz (5; short-range 40).
    pub bandwidth_khz: Option<f64>,
    /// Noise spectral level in the band, dB re 1 uPa^2/Hz (50; short-range 35).
    pub noise_level_db: Option<f64>,
    /// Spreading exponent k of k 10 log10(r) (1.5).
    pub spreading_exponent: Option<f64>,
    /// Bit rate, bit/s (500; short-range 32000).
    pub bit_rate_bps: Option<f64>,
    /// The preamble (detection and synchronisation) before the bits, s (0.2; short-range 0.02).
    pub preamble_s: Option<f64>,
    /// `psk` or `fsk` (psk).
    pub modulation: Option<Modulation>,
    /// Gilbert-Elliott burst losses `{ good_to_bad, bad_to_good, loss_in_bad }` (per packet).
    /// Default: none.
    pub burst: Option<Burst>,
    /// The vehicles' depth below the surface coordinator, m, for slant ranges (0).
    pub vehicle_depth_m: Option<f64>,
    /// `star` (reports to the coordinator, its commands back: the default), `peer` (every
    /// vehicle hears the others' reports) or `relay` (the coordinator rebroadcasts the fleet's
    /// states); `peer` and `relay` carry what a vehicle-side law needs (`[control] placement =
    /// "vehicle"`).
    pub topology: Topology,
}

/// A link's figures, resolved and checked.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkParams {
    /// c, m/s.
    pub sound_speed_mps: f64,
    /// One slot, in simulation steps.
    pub slot_steps: u64,
    /// One slot, s.
    pub slot_s: f64,
    /// One packet, s.
    pub packet_s: f64,
    /// Loss within the nominal range.
    pub loss_within_range: f64,
    /// m.
    pub nominal_range_m: f64,
    /// m.
    pub max_range_m: f64,
    /// Half duplex.
    pub half_duplex: bool,
    /// s.
    pub command_timeout_s: f64,
    /// The coordinator's place.
    pub site: CoordinatorSite,
    /// Which loss law.
    pub loss_model: LossModel,
    /// The SNR channel's figures (for [`LossModel::Snr`]).
    pub channel: SnrChannel,
    /// Burst losses, if any.
    pub burst: Option<Burst>,
    /// The vehicles' depth below a surface coordinator, m.
    pub vehicle_depth_m: f64,
    /// Bits of a vehicle's report ([`REPORT_BITS`]) and of the broadcast of every command.
    pub report_bits: f64,
    /// Bits of the coordinator's broadcast.
    pub broadcast_bits: f64,
    /// Per vehicle (index): its slot in the frame (1..), or `None` on board the coordinator's.
    pub slot_of: Vec<Option<u64>>,
    /// Slots per frame.
    pub slots: u64,
    /// The run's seed.
    pub seed: u64,
    /// Who hears whose packets.
    pub topology: Topology,
}

/// The random stream of link losses (see [`crate::current::uniform`]).
const UPLINK_STREAM: u64 = 0x6c69_6e6b_0000_0000; // "link"
const DOWNLINK_STREAM: u64 = 0x6c69_6e6b_8000_0000;
/// The streams of the burst chains (one per link direction and vehicle).
const BURST_UP_STREAM: u64 = 0x6275_7273_0000_0000; // "burs"
const BURST_DOWN_STREAM: u64 = 0x6275_7273_8000_0000;

/// The speed of sound in sea water when a link does not say, m/s.
pub const DEFAULT_SOUND_SPEED_MPS: f64 = 1500.0;
/// Bits of a position fix in the broadcast: the ping's tick (64) and x, y as 32-bit floats.
pub const FIX_BITS: f64 = 64.0 + 2.0 * 32.0;
/// The stream of fix losses.
const FIX_STREAM: u64 = 0x6669_7865_0000_0000; // "fixe"

/// Bits of one state report over an acoustic link: t, x, y, psi, u, v, r as 32-bit floats.
pub const REPORT_BITS: f64 = 7.0 * 32.0;
/// Bits of the broadcast's header (a 64-bit tick); each command adds two 32-bit floats.
pub const BROADCAST_HEADER_BITS: f64 = 64.0;
/// Bits of one vehicle's entry in a relay broadcast: x, y, psi, u, v, r as 32-bit floats and
/// the sample's age as a 16-bit count of control periods.
pub const RELAY_ENTRY_BITS: f64 = 6.0 * 32.0 + 16.0;
/// The streams of the loss draws and burst chains between two vehicles (`peer`): one per
/// (sender, receiver) pair.
const PEER_STREAM: u64 = 0x7065_6572_0000_0000; // "peer"
const BURST_PEER_STREAM: u64 = 0x7065_6572_8000_0000;

impl LinkConfig {
    /// True for the ideal link.
    pub fn is_ideal(&self) -> bool {
        self.preset == LinkPreset::Ideal
    }

    /// The figures for a fleet of `ids` (ascending) with simulation step `dt_s` and control
    /// period `control_steps` steps, or (field, why) for a value that cannot be. `None` for the
    /// ideal link (which takes no figures).
    pub fn resolve(
        &self,
        ids: &[u32],
        dt_s: f64,
        control_steps: u64,
        seed: u64,
    ) -> Result<Option<LinkParams>, (&'static str, String)> {
        if self.is_ideal() {
            return self.refuse_figures().map(|()| None);
        }
        let control_s = dt_s * control_steps as f64;
        let f = self.figures(control_s)?;
        let host = self.host(ids)?;
        // Slot 0 is the coordinator's; every vehicle not carrying it has the next.
        let mut next = 1;
        let slot_of: Vec<Option<u64>> = ids
            .iter()
            .map(|&id| {
                (Some(id) != host).then(|| {
                    next += 1;
                    next - 1
                })
            })
            .collect();
        let slots = next;
        let n = ids.len() as f64;
        let broadcast_bits = match self.topology {
            Topology::Star => BROADCAST_HEADER_BITS + 64.0 * n,
            Topology::Relay => BROADCAST_HEADER_BITS + RELAY_ENTRY_BITS * n,
            // The coordinator's slot is silent.
            Topology::Peer => 0.0,
        };
        f.refuse_short_packets(REPORT_BITS, broadcast_bits)?;
        let frame_s = slots as f64 * f.slot_s;
        let timeout = self.command_timeout_s.unwrap_or(3.0 * frame_s);
        if !(timeout.is_finite() && timeout > 0.0) {
            return Err(("command_timeout_s", format!("must be > 0, got {timeout}")));
        }
        let slot_steps = ((f.slot_s / control_s).round() as u64)
            .checked_mul(control_steps)
            .filter(|s| s.checked_mul(slots).is_some())
            .ok_or((
                "slot_s",
                format!("{} s is too many steps of {dt_s} s", f.slot_s),
            ))?;
        Ok(Some(LinkParams {
            sound_speed_mps: f.sound_speed_mps,
            slot_steps,
            slot_s: f.slot_s,
            packet_s: f.packet_s,
            loss_within_range: f.loss_within_range,
            nominal_range_m: f.nominal_range_m,
            max_range_m: f.max_range_m,
            half_duplex: self.half_duplex.unwrap_or(true),
            command_timeout_s: timeout,
            site: self.coordinator,
            loss_model: f.loss_model,
            channel: f.channel,
            burst: self.burst,
            vehicle_depth_m: f.vehicle_depth_m,
            report_bits: REPORT_BITS,
            broadcast_bits,
            slot_of,
            slots,
            seed,
            topology: self.topology,
        }))
    }
}

impl LinkParams {
    /// Steps per frame.
    pub fn frame_steps(&self) -> u64 {
        self.slot_steps * self.slots
    }

    /// One frame, s: how often each vehicle's state can reach the coordinator.
    pub fn frame_s(&self) -> f64 {
        self.slot_s * self.slots as f64
    }

    /// True if the coordinator broadcasts at step k.
    pub fn downlink_at(&self, k: u64) -> bool {
        k.is_multiple_of(self.frame_steps())
    }

    /// True if vehicle `i` (index) reports at step k.
    pub fn uplink_at(&self, i: usize, k: u64) -> bool {
        self.slot_of[i].is_some_and(|s| k % self.frame_steps() == s * self.slot_steps)
    }

    /// True if vehicle `i` is on board the coordinator's vehicle (no acoustic link).
    pub fn on_board(&self, i: usize) -> bool {
        self.slot_of[i].is_none()
    }

    /// The index of the vehicle carrying the coordinator, if one does.
    pub fn host(&self) -> Option<usize> {
        self.slot_of.iter().position(Option::is_none)
    }

    /// Loss probability of a packet of `bits` at `range_m`: the range law
    /// ([`LinkParams::range_loss`]) or the SNR's packet error rate.
    pub fn loss_probability(&self, range_m: f64, bits: f64) -> f64 {
        match self.loss_model {
            LossModel::Range => self.range_loss(range_m),
            LossModel::Snr => self.channel.packet_error_rate(range_m, bits),
        }
    }

    /// The range law: `loss_within_range` up to the nominal range, rising linearly to 1 at the
    /// maximum range, 1 beyond.
    pub fn range_loss(&self, range_m: f64) -> f64 {
        if range_m <= self.nominal_range_m {
            self.loss_within_range
        } else if range_m >= self.max_range_m {
            1.0
        } else {
            let f = (range_m - self.nominal_range_m) / (self.max_range_m - self.nominal_range_m);
            self.loss_within_range + f * (1.0 - self.loss_within_range)
        }
    }

    /// Seconds from the start of a packet's sending to its whole arrival over `range_m`.
    pub fn travel_s(&self, range_m: f64) -> f64 {
        self.packet_s + range_m / self.sound_speed_mps
    }

    /// The slant range between modems `horizontal_m` apart: through the vehicles' depth when
    /// the coordinator is on the surface (`to_surface`), level between vehicles.
    pub fn slant_m(&self, horizontal_m: f64, to_surface: bool) -> f64 {
        if to_surface {
            horizontal_m.hypot(self.vehicle_depth_m)
        } else {
            horizontal_m
        }
    }

    /// True if a packet of `bits` over `range_m` survives the seeded draw `index` of `stream`
    /// (and, with bursts, its link's chain at its packet `index / frame`: lost with
    /// `loss_in_bad` besides when bad).
    fn survives(
        &self,
        stream: u64,
        burst_stream: u64,
        index: u64,
        range_m: f64,
        bits: f64,
    ) -> bool {
        let p = self.loss_probability(range_m, bits);
        let p = match &self.burst {
            Some(b) if b.is_bad(self.seed, burst_stream, index / self.frame_steps()) => {
                1.0 - (1.0 - p) * (1.0 - b.loss_in_bad)
            }
            _ => p,
        };
        uniform(self.seed, stream, index) >= p
    }

    /// The fate of vehicle `i`'s report sent at step k from `range_m`: its arrival time (s
    /// after t_k), or `None` if it is lost (the range's draw, or, half duplex, it arrives while
    /// the coordinator broadcasts).
    pub fn uplink(&self, i: usize, k: u64, dt_s: f64, range_m: f64) -> Option<f64> {
        let travel = self.travel_s(range_m);
        let burst = BURST_UP_STREAM + i as u64;
        if !self.survives(
            UPLINK_STREAM + i as u64,
            burst,
            k,
            range_m,
            self.report_bits,
        ) {
            return None;
        }
        if self.half_duplex {
            // The coordinator sends [t_b, t_b + packet) at each frame start t_b; the report
            // is heard over [t + range / c, t + travel).
            let t = k as f64 * dt_s;
            let frame = self.frame_s();
            let start = t + range_m / self.sound_speed_mps;
            let first = (start / frame).floor();
            for f in [first, first + 1.0] {
                let tb = f * frame;
                if overlaps((start, t + travel), (tb, tb + self.packet_s)) {
                    return None;
                }
            }
        }
        Some(travel)
    }

    /// The fate of the broadcast of step k at vehicle `i` at `range_m`: its arrival time (s
    /// after t_k), or `None` if lost (the draw, or, half duplex, it arrives while vehicle i
    /// sends its own report).
    pub fn downlink(&self, i: usize, k: u64, dt_s: f64, range_m: f64) -> Option<f64> {
        let travel = self.travel_s(range_m);
        let burst = BURST_DOWN_STREAM + i as u64;
        if !self.survives(
            DOWNLINK_STREAM + i as u64,
            burst,
            k,
            range_m,
            self.broadcast_bits,
        ) {
            return None;
        }
        if let (true, Some(slot)) = (self.half_duplex, self.slot_of[i]) {
            let t = k as f64 * dt_s;
            let tx = t + slot as f64 * self.slot_s;
            let hear = (t + range_m / self.sound_speed_mps, t + travel);
            let frame = self.frame_s();
            if [tx - frame, tx]
                .iter()
                .any(|&s| overlaps(hear, (s, s + self.packet_s)))
            {
                return None;
            }
        }
        Some(travel)
    }

    /// The fate at vehicle `to` of vehicle `from`'s report sent at step k over `range_m`
    /// (`peer`): its arrival (s after t_k), or `None` if the pair's draw loses it. Half duplex
    /// and overlaps at the receiver are the medium's to check (it knows what else is sent).
    pub fn peer(&self, from: usize, to: usize, k: u64, range_m: f64) -> Option<f64> {
        let pair = ((from as u64) << 20) | to as u64;
        self.survives(
            PEER_STREAM + pair,
            BURST_PEER_STREAM + pair,
            k,
            range_m,
            self.report_bits,
        )
        .then(|| self.travel_s(range_m))
    }

    /// The intervals over which vehicle `i` sends in the frames around `t_s` (half duplex:
    /// it hears nothing then); none for a vehicle on board the coordinator's.
    pub fn sending_s(&self, i: usize, t_s: f64) -> impl Iterator<Item = (f64, f64)> + '_ {
        let frame = self.frame_s();
        let first = (t_s / frame).floor() - 1.0;
        let slot = self.slot_of[i];
        (0..3).filter_map(move |f| {
            let s = (first + f as f64) * frame + slot? as f64 * self.slot_s;
            Some((s, s + self.packet_s))
        })
    }

    /// The fate of vehicle `i`'s position fix measured at step k over `range_m` (it rides the
    /// broadcast of step k): its arrival (s after t_k), or `None` if lost, by the loss law for
    /// its bits and the vehicle's downlink burst chain (a bad channel loses both).
    pub fn fix(&self, i: usize, k: u64, range_m: f64) -> Option<f64> {
        let burst = BURST_DOWN_STREAM + i as u64;
        self.survives(FIX_STREAM + i as u64, burst, k, range_m, FIX_BITS)
            .then(|| self.travel_s(range_m))
    }

    /// The coordinator's position, given the host vehicle's (if it sits on one).
    pub fn coordinator_at(&self, host_m: Option<Vector2<f64>>) -> Vector2<f64> {
        match (self.site, host_m) {
            (CoordinatorSite::SurfaceM(p), _) => Vector2::new(p[0], p[1]),
            (CoordinatorSite::Vehicle(_), Some(p)) => p,
            (CoordinatorSite::Vehicle(_), None) => Vector2::zeros(),
        }
    }
}

/// True if the open intervals (a0, a1) and (b0, b1) share time.
pub(crate) fn overlaps(a: (f64, f64), b: (f64, f64)) -> bool {
    a.0 < b.1 && b.0 < a.1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn modem(ids: &[u32]) -> LinkParams {
        let c = LinkConfig {
            preset: LinkPreset::AcousticModem,
            ..Default::default()
        };
        c.resolve(ids, 0.01, 1, 7).unwrap().unwrap()
    }

    #[test]
    fn six_vehicles_on_4_s_slots_report_every_28_s() {
        let p = modem(&[1, 2, 3, 4, 5, 6]);
        assert_eq!(p.slots, 7);
        assert_eq!(p.frame_s(), 28.0);
        assert_eq!(p.slot_steps, 400);
        let reports: Vec<u64> = (0..6000).filter(|&k| p.uplink_at(2, k)).collect();
        assert_eq!(reports, vec![1200, 4000]);
        assert!(p.downlink_at(0) && p.downlink_at(2800) && !p.downlink_at(400));
        assert_eq!(p.command_timeout_s, 84.0);
    }

    #[test]
    fn a_coordinator_on_a_vehicle_gives_that_vehicle_no_slot() {
        let c = LinkConfig {
            preset: LinkPreset::AcousticModem,
            coordinator: CoordinatorSite::Vehicle(2),
            ..Default::default()
        };
        let p = c.resolve(&[1, 2, 3], 0.01, 1, 0).unwrap().unwrap();
        assert_eq!(p.slot_of, vec![Some(1), None, Some(2)]);
        assert_eq!(p.host(), Some(1));
        assert_eq!(p.frame_s(), 12.0);
    }

    #[test]
    fn the_snr_presets_lose_nothing_near_and_everything_far_and_a_bigger_fleet_loses_more() {
        let preset = |p: LinkPreset, ids: &[u32]| {
            LinkConfig {
                preset: p,
                ..Default::default()
            }
            .resolve(ids, 0.01, 1, 7)
            .unwrap()
            .unwrap()
        };
        let micro = preset(LinkPreset::MicroModem, &[1, 2, 3, 4, 5, 6]);
        assert_eq!(micro.loss_model, LossModel::Snr);
        assert!(micro.loss_probability(1000.0, REPORT_BITS) < 1e-9);
        assert!(micro.loss_probability(20_000.0, REPORT_BITS) > 0.999);
        // Where it starts to fail, the broadcast of six commands (448 bits) fails more often
        // than a 224-bit report.
        let edge = (1..400)
            .map(|i| f64::from(i) * 50.0)
            .find(|&r| micro.loss_probability(r, REPORT_BITS) > 0.01)
            .unwrap();
        assert!(
            micro.loss_probability(edge, micro.broadcast_bits)
                > micro.loss_probability(edge, REPORT_BITS)
        );
        let short = preset(LinkPreset::ShortRange, &[1, 2]);
        assert!(short.loss_probability(300.0, REPORT_BITS) < 1e-6);
        assert!(short.loss_probability(1500.0, REPORT_BITS) > 0.99);
        assert!(
            edge > 3000.0,
            "the Micro-Modem class carries kilometres: {edge} m"
        );
    }

    #[test]
    fn bursts_lose_more_packets_and_lose_them_together() {
        let mut p = modem(&[1]);
        p.half_duplex = false;
        p.loss_within_range = 0.0;
        let fates = |p: &LinkParams| -> Vec<bool> {
            (0..5000u64)
                .map(|n| {
                    p.uplink(0, n * p.frame_steps() + 400, 0.01, 100.0)
                        .is_none()
                })
                .collect()
        };
        assert!(
            fates(&p).iter().all(|&lost| !lost),
            "no loss without bursts"
        );
        p.burst = Some(Burst {
            good_to_bad: 0.02,
            bad_to_good: 0.2,
            loss_in_bad: 1.0,
        });
        let lost = fates(&p);
        let share = lost.iter().filter(|&&l| l).count() as f64 / lost.len() as f64;
        assert!((share - 0.02 / 0.22).abs() < 0.03, "lost {share}");
        // Losses come in runs: after a loss the next packet is lost far more often.
        let after = lost.windows(2).filter(|w| w[0] && w[1]).count() as f64
            / lost.iter().filter(|&&l| l).count() as f64;
        assert!(
            after > 0.7,
            "a loss is followed by a loss {after} of the time"
        );
    }

    #[test]
    fn loss_is_flat_within_the_nominal_range_then_rises_to_one() {
        let p = modem(&[1]);
        assert_eq!(p.range_loss(10.0), 0.05);
        assert_eq!(p.range_loss(1000.0), 0.05);
        assert!((p.range_loss(1500.0) - 0.525).abs() < 1e-12);
        assert_eq!(p.range_loss(2000.0), 1.0);
        assert_eq!(p.range_loss(5000.0), 1.0);
        assert_eq!(
            p.loss_probability(1500.0, REPORT_BITS),
            p.range_loss(1500.0)
        );
    }

    #[test]
    fn about_one_report_in_twenty_is_lost_within_range_and_all_beyond_it() {
        let mut p = modem(&[1]);
        p.half_duplex = false;
        let lost = (0..20_000)
            .filter(|&k| p.uplink(0, k, 0.01, 100.0).is_none())
            .count();
        assert!((800..1200).contains(&lost), "{lost} of 20000 lost");
        assert!((0..1000).all(|k| p.uplink(0, k, 0.01, 2500.0).is_none()));
        // One seed, one fate.
        assert_eq!(p.uplink(0, 77, 0.01, 100.0), p.uplink(0, 77, 0.01, 100.0));
    }

    #[test]
    fn a_packet_arrives_after_its_signal_and_the_sound_travel() {
        let mut p = modem(&[1, 2]);
        p.loss_within_range = 0.0;
        assert_eq!(p.uplink(0, 400, 0.01, 1500.0), Some(4.0));
        assert_eq!(p.downlink(1, 0, 0.01, 150.0), Some(3.1));
    }

    #[test]
    fn half_duplex_loses_what_arrives_while_the_receiver_sends() {
        // Two vehicles, slots of 4 s, packets of 3.5 s: vehicle 2 reports at 8 s, its signal
        // heard from 8 + r/c; the broadcast at 12 s blocks it when r/c > 0.5 s.
        let c = LinkConfig {
            preset: LinkPreset::AcousticModem,
            packet_s: Some(3.5),
            loss_within_range: Some(0.0),
            max_range_m: Some(1e5),
            nominal_range_m: Some(5e4),
            ..Default::default()
        };
        let mut p = c.resolve(&[1, 2], 0.01, 1, 0).unwrap().unwrap();
        assert!(p.uplink(1, 800, 0.01, 600.0).is_some());
        assert!(p.uplink(1, 800, 0.01, 900.0).is_none());
        p.half_duplex = false;
        assert!(p.uplink(1, 800, 0.01, 900.0).is_some());
        // Downlink: vehicle 1 sends over [4, 7.5); the broadcast at 0 is heard over
        // [r/c, 3.5 + r/c): blocked once r/c > 0.5 s.
        p.half_duplex = true;
        assert!(p.downlink(0, 0, 0.01, 600.0).is_some());
        assert!(p.downlink(0, 0, 0.01, 900.0).is_none());
    }

    #[test]
    fn the_ideal_link_takes_no_figures_and_bad_figures_are_named() {
        let ideal = LinkConfig {
            slot_s: Some(1.0),
            ..Default::default()
        };
        assert_eq!(ideal.resolve(&[1], 0.01, 1, 0).unwrap_err().0, "slot_s");
        assert_eq!(LinkConfig::default().resolve(&[1], 0.01, 1, 0), Ok(None));
        let bad = |c: LinkConfig| {
            LinkConfig {
                preset: LinkPreset::AcousticModem,
                ..c
            }
            .resolve(&[1, 2], 0.01, 5, 0)
            .unwrap_err()
            .0
        };
        let slot = LinkConfig {
            slot_s: Some(0.07),
            ..Default::default()
        };
        assert_eq!(bad(slot), "slot_s");
        let packet = LinkConfig {
            packet_s: Some(5.0),
            ..Default::default()
        };
        assert_eq!(bad(packet), "packet_s");
        let host = LinkConfig {
            coordinator: CoordinatorSite::Vehicle(9),
            ..Default::default()
        };
        assert_eq!(bad(host), "coordinator");
        let range = LinkConfig {
            max_range_m: Some(500.0),
            ..Default::default()
        };
        assert_eq!(bad(range), "max_range_m");
    }
}
