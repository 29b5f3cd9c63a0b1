//! The acoustic channel's loss laws: a packet's error probability from the signal-to-noise
//! ratio at the receiver ([`SnrChannel`]: source level, spreading and Thorp's absorption at the
//! modem's frequency, the noise in its band, the modulation's bit error rate and the packet's
//! bits), and losses that come in bursts ([`Burst`], a Gilbert-Elliott chain per link).
//!
//! Sources: Thorp's absorption and the practical spreading exponent as Stojanovic (2007, "On
//! the relationship between capacity and distance in an underwater acoustic communication
//! channel", ACM SIGMOBILE MC2R 11(4)) gives them; the bit error rates of non-coherent binary
//! FSK and coherent BPSK in white noise (Proakis, Digital Communications, 5th ed., sec. 4.3 and
//! 4.5); the two-state burst channel of Gilbert (1960) and Elliott (1963).

use crate::current::uniform;
use serde::{Deserialize, Serialize};

/// The modulation, for its bit error rate at a given Eb/N0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Modulation {
    /// Non-coherent binary FSK: `BER = exp(-Eb/N0 / 2) / 2` (the Micro-Modem's FH-FSK).
    Fsk,
    /// Coherent BPSK: `BER = Q(sqrt(2 Eb/N0)) = erfc(sqrt(Eb/N0)) / 2`.
    Psk,
}

/// A noise-limited acoustic channel between two modems.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnrChannel {
    /// Source level SL, dB re 1 uPa at 1 m.
    pub source_level_db: f64,
    /// Carrier frequency f, kHz (Thorp's absorption is taken there).
    pub frequency_khz: f64,
    /// Signal bandwidth B, Hz.
    pub bandwidth_hz: f64,
    /// Noise spectral level NL in the band, dB re 1 uPa^2/Hz.
    pub noise_level_db: f64,
    /// Spreading exponent k of `TL = k 10 log10(r)`: 1 cylindrical, 2 spherical, 1.5 practical.
    pub spreading_exponent: f64,
    /// Bit rate R, bit/s.
    pub bit_rate_bps: f64,
    /// The modulation.
    pub modulation: Modulation,
}

/// Thorp's absorption at `f_khz`, dB/km: `0.11 f^2 / (1 + f^2) + 44 f^2 / (4100 + f^2)
/// + 2.75e-4 f^2 + 0.003`.
pub fn thorp_db_per_km(f_khz: f64) -> f64 {
    let f2 = f_khz * f_khz;
    0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 2.75e-4 * f2 + 0.003
}

/// The complementary error function, to a relative error below 1.2e-7 (the Chebyshev fit of
/// Numerical Recipes' `erfcc`).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

impl SnrChannel {
    /// Transmission loss over `range_m`, dB: `k 10 log10(r) + a(f) r / 1000` (r at least 1 m).
    pub fn transmission_loss_db(&self, range_m: f64) -> f64 {
        let r = range_m.max(1.0);
        self.spreading_exponent * 10.0 * r.log10()
            + thorp_db_per_km(self.frequency_khz) * r / 1000.0
    }

    /// SNR in the band at `range_m`, dB: `SL - TL - (NL + 10 log10 B)`.
    pub fn snr_db(&self, range_m: f64) -> f64 {
        self.source_level_db
            - self.transmission_loss_db(range_m)
            - (self.noise_level_db + 10.0 * self.bandwidth_hz.log10())
    }

    /// The bit error rate at `range_m`: the modulation's at `Eb/N0 = SNR B / R`.
    pub fn bit_error_rate(&self, range_m: f64) -> f64 {
        let eb_n0 = 10f64.powf(self.snr_db(range_m) / 10.0) * self.bandwidth_hz / self.bit_rate_bps;
        match self.modulation {
            Modulation::Fsk => 0.5 * (-0.5 * eb_n0).exp(),
            Modulation::Psk => 0.5 * erfc(eb_n0.sqrt()),
        }
    }

    /// The error rate of a packet of `bits` at `range_m`: `1 - (1 - BER)^bits` (independent
    /// bit errors).
    pub fn packet_error_rate(&self, range_m: f64, bits: f64) -> f64 {
        let ber = self.bit_error_rate(range_m).clamp(0.0, 0.5);
        // (1 - p)^n as exp(n ln(1 - p)), exact for tiny p.
        -(bits * (-ber).ln_1p()).exp_m1()
    }
}

/// Gilbert-Elliott burst losses: each link (a vehicle's reports, or the broadcast to it) is in
/// a good or a bad state, moving between them once per packet; in the bad state a packet is
/// also lost with `loss_in_bad`. The mean burst lasts `1 / bad_to_good` packets; the chain
/// spends `good_to_bad / (good_to_bad + bad_to_good)` of the time bad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Burst {
    /// Probability of going bad at a packet, from good.
    pub good_to_bad: f64,
    /// Probability of recovering at a packet, from bad.
    pub bad_to_good: f64,
    /// Loss probability of a packet in the bad state.
    pub loss_in_bad: f64,
}

impl Burst {
    /// Each probability in [0, 1] and the chain able to leave the bad state: (field, why).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (field, x) in [
            ("burst.good_to_bad", self.good_to_bad),
            ("burst.bad_to_good", self.bad_to_good),
            ("burst.loss_in_bad", self.loss_in_bad),
        ] {
            if !(0.0..=1.0).contains(&x) {
                return Err((field, format!("must be a probability in [0, 1], got {x}")));
            }
        }
        if self.bad_to_good == 0.0 {
            return Err((
                "burst.bad_to_good",
                "must be > 0 (a link that never recovers is a lost one)".to_owned(),
            ));
        }
        Ok(())
    }

    /// True if the link of `stream` is bad at its packet `n` (the chain starts good at packet
    /// 0 and moves by the seeded draws of packets 1..=n: a pure function of the seed).
    pub fn is_bad(&self, seed: u64, stream: u64, n: u64) -> bool {
        let mut bad = false;
        for j in 1..=n {
            let u = uniform(seed, stream, j);
            bad = if bad {
                u >= self.bad_to_good
            } else {
                u < self.good_to_bad
            };
        }
        bad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn micro_modem() -> SnrChannel {
        SnrChannel {
            source_level_db: 185.0,
            frequency_khz: 25.0,
            bandwidth_hz: 4000.0,
            noise_level_db: 50.0,
            spreading_exponent: 1.5,
            bit_rate_bps: 80.0,
            modulation: Modulation::Fsk,
        }
    }

    #[test]
    fn thorps_absorption_is_the_textbooks_at_its_marks() {
        // Read off Stojanovic (2007), Fig. 1: about 1 dB/km at 10 kHz, some 30-35 at 100 kHz;
        // below 1 kHz under 0.1 dB/km.
        assert!(
            (thorp_db_per_km(10.0) - 1.2).abs() < 0.2,
            "{}",
            thorp_db_per_km(10.0)
        );
        assert!(
            (thorp_db_per_km(100.0) - 33.0).abs() < 2.0,
            "{}",
            thorp_db_per_km(100.0)
        );
        assert!(thorp_db_per_km(0.5) < 0.1);
    }

    #[test]
    fn erfc_matches_its_known_values() {
        for (x, want) in [
            (0.0, 1.0),
            (0.5, 0.479_500_122),
            (1.0, 0.157_299_207),
            (2.0, 0.004_677_735),
            (-1.0, 1.842_700_793),
        ] {
            assert!((erfc(x) - want).abs() < 2e-7 * want.max(1e-3), "erfc({x})");
        }
    }

    #[test]
    fn the_packet_error_rate_rises_from_none_to_all_with_range() {
        let c = micro_modem();
        let mut last = 0.0;
        for r in [
            100.0, 1000.0, 3000.0, 5000.0, 6000.0, 7000.0, 8000.0, 20_000.0,
        ] {
            let per = c.packet_error_rate(r, 224.0);
            assert!((0.0..=1.0).contains(&per) && per >= last, "{r} m: {per}");
            last = per;
        }
        assert!(c.packet_error_rate(2000.0, 224.0) < 1e-6);
        assert!(c.packet_error_rate(20_000.0, 224.0) > 0.999);
        // More bits, more loss; a higher rate (less energy per bit), more loss.
        let r = 6500.0;
        let faster = SnrChannel {
            bit_rate_bps: 800.0,
            ..c
        };
        assert!(c.packet_error_rate(r, 2240.0) > c.packet_error_rate(r, 224.0));
        assert!(faster.packet_error_rate(r, 224.0) > c.packet_error_rate(r, 224.0));
    }

    #[test]
    fn a_burst_chain_spends_its_stationary_share_bad_in_runs_of_its_mean_length() {
        let b = Burst {
            good_to_bad: 0.05,
            bad_to_good: 0.25,
            loss_in_bad: 1.0,
        };
        let states: Vec<bool> = (0..20_000).map(|n| b.is_bad(7, 3, n)).collect();
        let share = states.iter().filter(|&&s| s).count() as f64 / states.len() as f64;
        assert!((share - 0.05 / 0.3).abs() < 0.02, "bad {share}");
        let runs = states.windows(2).filter(|w| !w[0] && w[1]).count() as f64;
        let mean_run = states.iter().filter(|&&s| s).count() as f64 / runs;
        assert!(
            (mean_run - 4.0).abs() < 0.5,
            "mean burst {mean_run} packets"
        );
        assert_eq!(
            b.is_bad(7, 3, 1234),
            states[1234],
            "a pure function of the seed"
        );
    }
}
