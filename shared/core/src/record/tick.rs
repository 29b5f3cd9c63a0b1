//! The coordinator's replay record of a realtime run ([`TickRecord`]): at each tick of its loop,
//! which state sample of each vehicle it held (by the sample's step and its sender's
//! incarnation), who it lost or took back into the formation, and whether it re-derived the
//! controller and stepped. With the vehicles' records (each row says which command the vehicle
//! followed) this is all that a realtime run's outputs depend on beyond the scenario: which
//! sample the coordinator used, and which command a vehicle applied, are the scheduler's
//! choices, and `shoal replay` feeds them back.

/// What one tick changed of one vehicle's membership.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MemberChange {
    /// Lost at this tick, with the cause's code ([`crate::event::LossCause::code`]).
    pub lost: Option<u8>,
    /// Taken back into the formation at this tick (after any loss).
    pub rejoined: bool,
}

/// One vehicle's entry in a [`TickRecord`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TickMember {
    /// The sample the coordinator held at the tick's step: (its step, its sender's
    /// incarnation); None if it had none.
    pub sample: Option<(u64, u32)>,
    /// What the tick changed.
    pub change: MemberChange,
}

/// One tick of a realtime coordinator: tick k, its incarnation, whether it re-derived the
/// controller and stepped, and an entry per vehicle.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TickRecord {
    /// The tick (simulation step).
    pub k: u64,
    /// The coordinator's restart count.
    pub incarnation: u32,
    /// The controller was re-derived for the active vehicles (after the changes).
    pub reconfigured: bool,
    /// It stepped (every active vehicle had a state): a formation record and commands.
    pub stepped: bool,
    /// Entry i: vehicle i + 1.
    pub members: Vec<TickMember>,
}

/// The binary layout of a fleet of `n`'s [`TickRecord`]s, little-endian: `k` (u64),
/// `incarnation` (u32), flags (u32: bit 0 reconfigured, bit 1 stepped); per vehicle its
/// sample's step (u64, `u64::MAX`: none), the sample's incarnation (u32) and its change (u32:
/// bit 0 lost, bit 1 rejoined, bits 8-15 the loss cause's code); then 4 reserved bytes and the
/// commit word (the commit word last, so a record cut by its writer's death is never taken).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickLayout {
    /// Fleet size.
    pub n: usize,
}

const NONE: u64 = u64::MAX;

impl TickLayout {
    /// Bytes of one record (a multiple of 8).
    pub fn bytes(&self) -> usize {
        16 + 16 * self.n + 8
    }

    /// Appends `r` (of a fleet of `self.n`), committed, to `out`.
    pub fn push(&self, out: &mut Vec<u8>, r: &TickRecord) {
        let head = TickRecord {
            members: Vec::new(),
            ..*r
        };
        self.push_members(out, &head, r.members.iter().copied());
    }

    /// Appends the record of `head` (its `members` ignored) with the entries `members` (the
    /// first `self.n`; missing ones as none), committed, to `out`: a writer's hot path needs
    /// no [`TickRecord`] of its own.
    pub fn push_members(
        &self,
        out: &mut Vec<u8>,
        head: &TickRecord,
        members: impl Iterator<Item = TickMember>,
    ) {
        out.extend_from_slice(&head.k.to_le_bytes());
        out.extend_from_slice(&head.incarnation.to_le_bytes());
        let flags = u32::from(head.reconfigured) | (u32::from(head.stepped) << 1);
        out.extend_from_slice(&flags.to_le_bytes());
        let mut members = members.chain(std::iter::repeat(TickMember::default()));
        for _ in 0..self.n {
            let m = members.next().unwrap_or_default();
            let (seq, inc) = m.sample.unwrap_or((NONE, 0));
            out.extend_from_slice(&seq.to_le_bytes());
            out.extend_from_slice(&inc.to_le_bytes());
            let change = m.change.lost.map_or(0, |c| 1 | (u32::from(c) << 8))
                | (u32::from(m.change.rejoined) << 1);
            out.extend_from_slice(&change.to_le_bytes());
        }
        out.extend_from_slice(&0u32.to_le_bytes());
        out.extend_from_slice(&super::TrajectoryRecord::COMMITTED.to_le_bytes());
    }

    fn u64_at(rec: &[u8], at: usize) -> u64 {
        let mut b = [0u8; 8];
        b.copy_from_slice(&rec[at..at + 8]);
        u64::from_le_bytes(b)
    }

    fn u32_at(rec: &[u8], at: usize) -> u32 {
        let mut b = [0u8; 4];
        b.copy_from_slice(&rec[at..at + 4]);
        u32::from_le_bytes(b)
    }

    /// The record at the start of `rec`, if it is a complete, committed one.
    pub fn read(&self, rec: &[u8]) -> Option<TickRecord> {
        let n = self.bytes();
        if rec.len() < n || Self::u32_at(rec, n - 4) != super::TrajectoryRecord::COMMITTED {
            return None;
        }
        let flags = Self::u32_at(rec, 12);
        let members = (0..self.n)
            .map(|i| {
                let at = 16 + 16 * i;
                let seq = Self::u64_at(rec, at);
                let inc = Self::u32_at(rec, at + 8);
                let change = Self::u32_at(rec, at + 12);
                TickMember {
                    sample: (seq != NONE).then_some((seq, inc)),
                    change: MemberChange {
                        lost: (change & 1 != 0).then_some((change >> 8) as u8),
                        rejoined: change & 2 != 0,
                    },
                }
            })
            .collect();
        Some(TickRecord {
            k: Self::u64_at(rec, 0),
            incarnation: Self::u32_at(rec, 8),
            reconfigured: flags & 1 != 0,
            stepped: flags & 2 != 0,
            members,
        })
    }

    /// The complete records at the start of a file's bytes, up to the first that is not.
    pub fn read_all<'a>(&self, bytes: &'a [u8]) -> impl Iterator<Item = TickRecord> + 'a {
        let this = *self;
        bytes.chunks(self.bytes()).map_while(move |r| this.read(r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn member() -> impl Strategy<Value = TickMember> {
        (
            proptest::option::of((0..u64::MAX - 1, any::<u32>())),
            proptest::option::of(any::<u8>()),
            any::<bool>(),
        )
            .prop_map(|(sample, lost, rejoined)| TickMember {
                sample,
                change: MemberChange { lost, rejoined },
            })
    }

    proptest! {
        #[test]
        fn a_tick_record_reads_back_as_it_was_written(
            k in any::<u64>(),
            incarnation in any::<u32>(),
            reconfigured in any::<bool>(),
            stepped in any::<bool>(),
            members in proptest::collection::vec(member(), 0..12),
        ) {
            let layout = TickLayout { n: members.len() };
            let r = TickRecord { k, incarnation, reconfigured, stepped, members };
            let mut bytes = Vec::new();
            layout.push(&mut bytes, &r);
            layout.push(&mut bytes, &r);
            prop_assert_eq!(bytes.len(), 2 * layout.bytes());
            prop_assert_eq!(bytes.len() % 8, 0);
            let back: Vec<_> = layout.read_all(&bytes).collect();
            prop_assert_eq!(back, vec![r.clone(), r]);
        }
    }

    #[test]
    fn a_tick_record_cut_by_its_writers_death_is_not_read() {
        let layout = TickLayout { n: 3 };
        let r = TickRecord {
            k: 7,
            members: vec![TickMember::default(); 3],
            ..Default::default()
        };
        let mut bytes = Vec::new();
        layout.push(&mut bytes, &r);
        layout.push(&mut bytes, &r);
        bytes.truncate(bytes.len() - 1);
        assert_eq!(layout.read_all(&bytes).count(), 1);
        bytes.truncate(layout.bytes());
        let last = layout.bytes() - 1;
        bytes[last] = 0;
        assert_eq!(layout.read_all(&bytes).count(), 0);
    }
}
