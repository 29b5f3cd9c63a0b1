//! The rejoin glide: how a vehicle that comes back into the formation (thawed, restarted, or
//! every vehicle when a restarted coordinator takes over) is led back to its slot.
//!
//! The formation law, eq. (43)-(44) with `U = Phi^-1 F`, is linear in the errors: a vehicle
//! back 60 m behind its slot is a command 60 times that of a 1 m error, and through `Phi^-1`
//! every vehicle's command carries part of it — the fleet lurched to 8 m/s after a freeze
//! that its own start-up (4.6 m/s) never approached. So for the controller a rejoining vehicle
//! is measured against a target that starts where the vehicle came back and glides to its slot
//! at a set speed: it sees a vehicle in its slot at first, and a slot that recedes at that
//! speed. The vehicle closes the gap at the glide's pace; once the glide ends it is an
//! ordinary member. Pure arithmetic over explicit state and time.

use nalgebra::Vector2;

/// Speed at which a rejoining vehicle's target glides to its slot, m/s. On the hexagon (a 3 m/s
/// path) a vehicle frozen for 20 s then peaks at 4.46 m/s surge, under the fleet's own
/// start-up peak of 4.56 m/s (at 1 m/s it was 4.68), and is in its slot 40 s later.
pub const GLIDE_SPEED_MPS: f64 = 0.75;

/// One rejoining vehicle's glide: the offset of its target from its slot, shrinking along a
/// straight line at a constant speed to zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Glide {
    /// When it came back, s.
    pub start_t_s: f64,
    /// Where it was relative to its slot then (position minus slot target), m.
    pub offset0_m: Vector2<f64>,
    /// How fast the offset shrinks, m/s.
    pub speed_mps: f64,
}

impl Glide {
    /// The glide of a vehicle at `position_m` whose slot target is `slot_target_m` at `t_s`.
    pub fn new(t_s: f64, position_m: Vector2<f64>, slot_target_m: Vector2<f64>) -> Self {
        Self {
            start_t_s: t_s,
            offset0_m: position_m - slot_target_m,
            speed_mps: GLIDE_SPEED_MPS,
        }
    }

    /// The target's offset from the slot at `t_s`, m, and its rate, m/s (zero once done).
    pub fn offset_at(&self, t_s: f64) -> (Vector2<f64>, Vector2<f64>) {
        let len = self.offset0_m.norm();
        let left = len - self.speed_mps * (t_s - self.start_t_s).max(0.0);
        if !(len > 0.0 && left > 0.0) {
            return (Vector2::zeros(), Vector2::zeros());
        }
        let dir = self.offset0_m / len;
        (dir * left, -dir * self.speed_mps)
    }

    /// True once the target is the slot itself.
    pub fn done(&self, t_s: f64) -> bool {
        self.offset_at(t_s).0 == Vector2::zeros()
    }

    /// What the controller is to see of the vehicle at `t_s`: its position and velocity
    /// relative to the gliding target instead of its slot.
    pub fn seen(
        &self,
        t_s: f64,
        position_m: Vector2<f64>,
        velocity_mps: Vector2<f64>,
    ) -> (Vector2<f64>, Vector2<f64>) {
        let (offset, rate) = self.offset_at(t_s);
        (position_m - offset, velocity_mps - rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_vehicle_back_60_m_behind_is_seen_in_its_slot_then_led_in_at_the_glide_speed() {
        let slot = Vector2::new(10.0, 0.0);
        let g = Glide::new(100.0, Vector2::new(-50.0, 0.0), slot);
        let (p, v) = g.seen(100.0, Vector2::new(-50.0, 0.0), Vector2::new(0.2, 0.0));
        assert_eq!(p, slot, "no error at first");
        assert_eq!(
            v,
            Vector2::new(0.2 - GLIDE_SPEED_MPS, 0.0),
            "a slot receding at the glide speed"
        );
        // Standing still, it is 30 s of glide behind its (moving) target after 30 s.
        let (p, _) = g.seen(130.0, Vector2::new(-50.0, 0.0), Vector2::zeros());
        let behind = 30.0 * GLIDE_SPEED_MPS;
        assert!((p - (slot - Vector2::new(behind, 0.0))).norm() < 1e-9);
        let ends = 100.0 + 60.0 / GLIDE_SPEED_MPS;
        assert!(!g.done(ends - 0.1) && g.done(ends));
        let (p, v) = g.seen(200.0, Vector2::new(3.0, 4.0), Vector2::new(1.0, 1.0));
        assert_eq!(
            (p, v),
            (Vector2::new(3.0, 4.0), Vector2::new(1.0, 1.0)),
            "an ordinary member"
        );
    }

    proptest! {
        #[test]
        fn the_offset_only_shrinks_along_its_line_and_never_overshoots(
            x in -1e3..1e3f64, y in -1e3..1e3f64, dt in 0.0..2e3f64, later in 0.0..10.0f64,
        ) {
            let g = Glide::new(5.0, Vector2::new(x, y), Vector2::zeros());
            let (a, _) = g.offset_at(5.0 + dt);
            let (b, _) = g.offset_at(5.0 + dt + later);
            prop_assert!(b.norm() <= a.norm() + 1e-9);
            prop_assert!(a.norm() <= g.offset0_m.norm() + 1e-9);
            // Same direction as the start (or zero): never past the slot.
            prop_assert!(a.dot(&g.offset0_m) >= 0.0);
        }
    }
}
