//! A `[link]` table's figures: each preset's, with the scenario's overrides, checked
//! ([`Figures`]); and the one-line refusals of what cannot be (a figure on the ideal link, a
//! slot that is not a whole number of control periods, a packet too short for its preamble and
//! bits).

use super::channel::{Modulation, SnrChannel};
use super::{CoordinatorSite, LinkConfig, LinkPreset};
use serde::{Deserialize, Serialize};

/// How a packet's loss is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossModel {
    /// `loss_within_range` up to `nominal_range_m`, rising linearly to 1 at `max_range_m`.
    Range,
    /// The packet error rate of the signal-to-noise ratio ([`SnrChannel`]).
    Snr,
}

/// A link's figures, the preset's with the overrides, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Figures {
    pub(super) sound_speed_mps: f64,
    pub(super) slot_s: f64,
    pub(super) packet_s: f64,
    pub(super) loss_within_range: f64,
    pub(super) nominal_range_m: f64,
    pub(super) max_range_m: f64,
    pub(super) loss_model: LossModel,
    pub(super) channel: SnrChannel,
    pub(super) preamble_s: f64,
    pub(super) vehicle_depth_m: f64,
}

/// A preset's figures before the overrides: the range law's, then the SNR channel's.
struct PresetFigures {
    slot_s: f64,
    packet_s: f64,
    nominal_range_m: f64,
    max_range_m: f64,
    loss_model: LossModel,
    source_level_db: f64,
    frequency_khz: f64,
    bandwidth_khz: f64,
    noise_level_db: f64,
    bit_rate_bps: f64,
    preamble_s: f64,
}

impl LinkPreset {
    /// The preset's figures (docs/models.md, "The acoustic channel", gives their sources).
    fn figures(self) -> PresetFigures {
        // The WHOI Micro-Modem class: its 25 kHz band, PSK in 5 kHz (Freitag et al. 2005;
        // acomms.whoi.edu: 80-5400 bit/s, packets of about 3 s of signal). 500 bit/s is an
        // estimate between its PSK rates; the source level (185 dB re 1 uPa at 1 m) and the
        // noise (50 dB re 1 uPa^2/Hz at 25 kHz, a Wenz-curve level for moderate sea states)
        // are estimates.
        let micro = PresetFigures {
            slot_s: 4.0,
            packet_s: 3.0,
            nominal_range_m: 1000.0,
            max_range_m: 2000.0,
            loss_model: LossModel::Range,
            source_level_db: 185.0,
            frequency_khz: 25.0,
            bandwidth_khz: 5.0,
            noise_level_db: 50.0,
            bit_rate_bps: 500.0,
            preamble_s: 0.2,
        };
        match self {
            // The ideal link takes no figures; these are never used.
            Self::Ideal | Self::AcousticModem => micro,
            Self::MicroModem => PresetFigures {
                loss_model: LossModel::Snr,
                ..micro
            },
            // A high-frequency modem of the class sold for short ranges (100-200 kHz band,
            // tens of kbit/s, some hundreds of metres): every figure an estimate of that class,
            // not one product's data sheet.
            Self::ShortRange => PresetFigures {
                slot_s: 0.2,
                packet_s: 0.05,
                nominal_range_m: 300.0,
                max_range_m: 1000.0,
                loss_model: LossModel::Snr,
                source_level_db: 175.0,
                frequency_khz: 150.0,
                bandwidth_khz: 40.0,
                noise_level_db: 35.0,
                bit_rate_bps: 32_000.0,
                preamble_s: 0.02,
            },
        }
    }
}

impl LinkConfig {
    /// The ideal link takes no figures: the first one set is named.
    pub(super) fn refuse_figures(&self) -> Result<(), (&'static str, String)> {
        let overridden = [
            ("sound_speed_mps", self.sound_speed_mps.is_some()),
            ("slot_s", self.slot_s.is_some()),
            ("packet_s", self.packet_s.is_some()),
            ("loss_within_range", self.loss_within_range.is_some()),
            ("nominal_range_m", self.nominal_range_m.is_some()),
            ("max_range_m", self.max_range_m.is_some()),
            ("half_duplex", self.half_duplex.is_some()),
            ("command_timeout_s", self.command_timeout_s.is_some()),
            (
                "coordinator",
                self.coordinator != CoordinatorSite::default(),
            ),
            ("loss_model", self.loss_model.is_some()),
            ("source_level_db", self.source_level_db.is_some()),
            ("frequency_khz", self.frequency_khz.is_some()),
            ("bandwidth_khz", self.bandwidth_khz.is_some()),
            ("noise_level_db", self.noise_level_db.is_some()),
            ("spreading_exponent", self.spreading_exponent.is_some()),
            ("bit_rate_bps", self.bit_rate_bps.is_some()),
            ("preamble_s", self.preamble_s.is_some()),
            ("modulation", self.modulation.is_some()),
            ("burst", self.burst.is_some()),
            ("vehicle_depth_m", self.vehicle_depth_m.is_some()),
            ("topology", self.topology != super::Topology::Star),
        ];
        match overridden.iter().find(|(_, set)| *set) {
            Some((field, _)) => Err((
                field,
                "the ideal link takes no figures: set a preset (acoustic-modem, micro-modem, \
                 short-range)"
                    .to_owned(),
            )),
            None => Ok(()),
        }
    }

    /// The preset's figures with the scenario's overrides, checked, for a control period of
    /// `control_s`.
    pub(super) fn figures(&self, control_s: f64) -> Result<Figures, (&'static str, String)> {
        let d = self.preset.figures();
        let f = Figures {
            sound_speed_mps: self
                .sound_speed_mps
                .unwrap_or(super::DEFAULT_SOUND_SPEED_MPS),
            slot_s: self.slot_s.unwrap_or(d.slot_s),
            packet_s: self.packet_s.unwrap_or(d.packet_s),
            loss_within_range: self.loss_within_range.unwrap_or(0.05),
            nominal_range_m: self.nominal_range_m.unwrap_or(d.nominal_range_m),
            max_range_m: self.max_range_m.unwrap_or(d.max_range_m),
            loss_model: self.loss_model.unwrap_or(d.loss_model),
            channel: SnrChannel {
                source_level_db: self.source_level_db.unwrap_or(d.source_level_db),
                frequency_khz: self.frequency_khz.unwrap_or(d.frequency_khz),
                bandwidth_hz: 1000.0 * self.bandwidth_khz.unwrap_or(d.bandwidth_khz),
                noise_level_db: self.noise_level_db.unwrap_or(d.noise_level_db),
                spreading_exponent: self.spreading_exponent.unwrap_or(1.5),
                bit_rate_bps: self.bit_rate_bps.unwrap_or(d.bit_rate_bps),
                modulation: self.modulation.unwrap_or(Modulation::Psk),
            },
            preamble_s: self.preamble_s.unwrap_or(d.preamble_s),
            vehicle_depth_m: self.vehicle_depth_m.unwrap_or(0.0),
        };
        f.check(control_s)?;
        if let Some(b) = &self.burst {
            b.validate()?;
        }
        Ok(f)
    }

    /// The vehicle that carries the coordinator's modem (None: it is on the surface, at a
    /// finite position), checked against the fleet `ids`.
    pub(super) fn host(&self, ids: &[u32]) -> Result<Option<u32>, (&'static str, String)> {
        match self.coordinator {
            CoordinatorSite::Vehicle(id) if !ids.contains(&id) => {
                Err(("coordinator", format!("vehicle {id} is not in the fleet")))
            }
            CoordinatorSite::Vehicle(id) => Ok(Some(id)),
            CoordinatorSite::SurfaceM(p) if !(p[0].is_finite() && p[1].is_finite()) => Err((
                "coordinator",
                format!("surface_m must be finite, got {p:?}"),
            )),
            CoordinatorSite::SurfaceM(_) => Ok(None),
        }
    }
}

impl Figures {
    /// Every figure finite and in its range, the slot a whole number of control periods.
    fn check(&self, control_s: f64) -> Result<(), (&'static str, String)> {
        let c = &self.channel;
        for (field, x) in [
            ("sound_speed_mps", self.sound_speed_mps),
            ("slot_s", self.slot_s),
            ("packet_s", self.packet_s),
            ("loss_within_range", self.loss_within_range),
            ("nominal_range_m", self.nominal_range_m),
            ("max_range_m", self.max_range_m),
            ("source_level_db", c.source_level_db),
            ("frequency_khz", c.frequency_khz),
            ("bandwidth_khz", c.bandwidth_hz),
            ("noise_level_db", c.noise_level_db),
            ("spreading_exponent", c.spreading_exponent),
            ("bit_rate_bps", c.bit_rate_bps),
            ("preamble_s", self.preamble_s),
            ("vehicle_depth_m", self.vehicle_depth_m),
        ] {
            if !x.is_finite() {
                return Err((field, format!("must be a finite number, got {x}")));
            }
        }
        for (field, x) in [
            ("sound_speed_mps", self.sound_speed_mps),
            ("frequency_khz", c.frequency_khz),
            ("bandwidth_khz", c.bandwidth_hz),
            ("spreading_exponent", c.spreading_exponent),
            ("bit_rate_bps", c.bit_rate_bps),
        ] {
            if x <= 0.0 {
                return Err((field, format!("must be > 0, got {x}")));
            }
        }
        for (field, x) in [
            ("preamble_s", self.preamble_s),
            ("vehicle_depth_m", self.vehicle_depth_m),
            ("nominal_range_m", self.nominal_range_m),
        ] {
            if x < 0.0 {
                return Err((field, format!("must be >= 0, got {x}")));
            }
        }
        self.check_schedule(control_s)
    }

    /// The slot, the packet within it, the loss and ranges of the range law.
    fn check_schedule(&self, control_s: f64) -> Result<(), (&'static str, String)> {
        let slot_s = self.slot_s;
        let periods = slot_s / control_s;
        if slot_s > 86_400.0 {
            return Err((
                "slot_s",
                format!("must be at most a day (86400 s), got {slot_s}"),
            ));
        }
        if slot_s <= 0.0 || (periods - periods.round()).abs() > 1e-6 || periods.round() < 1.0 {
            return Err((
                "slot_s",
                format!(
                    "must be a positive multiple of the control period {control_s} s, got {slot_s}"
                ),
            ));
        }
        if !(0.0..=slot_s).contains(&self.packet_s) {
            return Err((
                "packet_s",
                format!("must be in [0, slot_s = {slot_s}], got {}", self.packet_s),
            ));
        }
        if !(0.0..=1.0).contains(&self.loss_within_range) {
            return Err((
                "loss_within_range",
                format!("must be in [0, 1], got {}", self.loss_within_range),
            ));
        }
        if self.max_range_m <= self.nominal_range_m {
            return Err((
                "max_range_m",
                format!(
                    "must be > nominal_range_m = {}, got {}",
                    self.nominal_range_m, self.max_range_m
                ),
            ));
        }
        Ok(())
    }

    /// A packet holds its preamble and its bits: `packet_s >= preamble_s + bits / bit_rate` for
    /// the report (`report_bits`) and the broadcast (`broadcast_bits`).
    pub(super) fn refuse_short_packets(
        &self,
        report_bits: f64,
        broadcast_bits: f64,
    ) -> Result<(), (&'static str, String)> {
        let rate = self.channel.bit_rate_bps;
        let broadcast = if broadcast_bits > 0.0 {
            "the broadcast"
        } else {
            "a report"
        };
        for (what, bits) in [("a report", report_bits), (broadcast, broadcast_bits)] {
            let need = self.preamble_s + bits / rate;
            if self.packet_s + 1e-12 < need {
                return Err((
                    "packet_s",
                    format!(
                        "{} s cannot hold {what}: a {} s preamble and {bits} bits at {rate} bit/s \
                         take {need:.4} s",
                        self.packet_s, self.preamble_s
                    ),
                ));
            }
        }
        Ok(())
    }
}
