//! The lockstep gate (a header page and one word per vehicle, sized by the fleet) and the
//! launcher's [`GateBell`].

use super::error::ProtocolError;
use super::names::IpcNamespace;
use crate::futex::WAKE_ALL;
use crate::shm::SharedMap;
use std::cell::Cell;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// The lockstep wake-up gate: one shared segment (`/dev/shm/<prefix>shoal_gate`, removed with the
/// run's other segments) holding the futex words (this header, its first page) and the board
/// announcements (one word per vehicle after it, so the fleet has no fixed limit). The values travel
/// on iceoryx2 blackboards; the gate says when to look (iceoryx2's event services cost a Unix
/// datagram per wake-up plus a scan of the event bit set) and which board incarnation to read.
/// Vehicles bump `arrived` after writing a state and wake the coordinator only when the count
/// since the last command reaches the number of vehicles that command addressed (one
/// FUTEX_WAKE per tick instead of N); the coordinator bumps `command` after writing the commands
/// and wakes every vehicle with one FUTEX_WAKE. Every wait still has a finite timeout, so a
/// vehicle that never arrives (dead, hung) costs the same liveness checks as before.
#[repr(C)]
pub(crate) struct GatePage {
    /// States published (wrapping).
    pub(crate) arrived: AtomicU32,
    /// Value of `arrived` when the last command was published.
    pub(crate) base: AtomicU32,
    /// States expected for that command (vehicles it addressed); 0: wake on any.
    pub(crate) expected: AtomicU32,
    /// Commands published (wrapping).
    pub(crate) command: AtomicU32,
    /// Child exits the launcher has rung the gate for (wrapping), see [`GateBell`].
    pub(crate) exits: AtomicU32,
    /// Generation + 1 of the command board to read (0: none yet).
    pub(crate) command_board: AtomicU32,
}

/// The header's page; the state board words start after it (a page of their own, so that the
/// announcements a restart writes never share a cache line with the per-tick futex words).
const HEADER_BYTES: usize = 4096;
const _: () = assert!(std::mem::size_of::<GatePage>() <= HEADER_BYTES);

/// Bytes of the gate of a fleet of `n`: the header page, then one word per vehicle, in pages.
pub(crate) fn gate_bytes(n: usize) -> usize {
    HEADER_BYTES + (n * std::mem::size_of::<AtomicU32>()).div_ceil(HEADER_BYTES) * HEADER_BYTES
}

pub(crate) struct Gate {
    /// The header page, then `n` state board words.
    map: SharedMap,
    /// State board words mapped.
    n: usize,
}

// SAFETY: the gate is a shared mapping owned by its `Gate` for the Gate's whole life, and only
// its atomics are ever accessed (from any thread, as from any process). The launcher's bell
// and a host bridge's relays (written from Zenoh's threads) share it across threads.
unsafe impl Send for Gate {}
// SAFETY: as above: shared access goes through atomics only.
unsafe impl Sync for Gate {}

impl Gate {
    /// Maps (creating or growing it if needed) the gate of the namespace for a fleet of `n`
    /// (0: the header only, as the launcher's bell needs).
    pub(crate) fn open(ns: &IpcNamespace, n: usize) -> Result<Self, ProtocolError> {
        use rustix::fs::Mode;
        use rustix::shm::OFlags;
        let err = |what: &'static str| {
            move |e: rustix::io::Errno| ProtocolError::Ipc {
                what: format!("lockstep gate: {what}"),
                detail: std::io::Error::from(e).to_string(),
            }
        };
        let name = format!("/{}shoal_gate", ns.prefix);
        let fd = rustix::shm::open(
            name.as_str(),
            OFlags::RDWR | OFlags::CREATE,
            Mode::RUSR | Mode::WUSR,
        )
        .map_err(err("shm_open"))?;
        let bytes = gate_bytes(n);
        let size = rustix::fs::fstat(&fd).map_err(err("fstat"))?.st_size;
        // A fresh segment is zero-filled; growing it never changes existing words (every
        // process of a fleet asks for the same size, the launcher's bell for the header only).
        if size < bytes as i64 {
            rustix::fs::ftruncate(&fd, bytes as u64).map_err(err("ftruncate"))?;
        }
        let map = SharedMap::new(&fd, bytes).map_err(|e| ProtocolError::Ipc {
            what: "lockstep gate: mmap".into(),
            detail: format!("{e}{}", super::error::shm_full_hint(super::error::SHM_DIR)),
        })?;
        Ok(Self { map, n })
    }

    pub(crate) fn page(&self) -> &GatePage {
        // SAFETY: a page-aligned page mapped in `open` for as long as `self`; a fresh page is
        // zeroed, a valid `GatePage`; only atomics are accessed.
        unsafe { &*self.map.as_ptr().cast::<GatePage>() }
    }

    /// Entry i: generation + 1 of vehicle i + 1's state board (0: none yet).
    pub(crate) fn state_boards(&self) -> &[AtomicU32] {
        // SAFETY: `open` mapped `gate_bytes(n)` bytes, the header page and then at least `n`
        // aligned u32 words, for as long as `self`; zeroed words are valid atomics, and only
        // atomics are accessed.
        unsafe {
            std::slice::from_raw_parts(
                self.map.as_ptr().add(HEADER_BYTES).cast::<AtomicU32>(),
                self.n,
            )
        }
    }

    /// Waits (shared futex) while `word` still holds `seen`, at most `timeout`. True if the
    /// word changed; false on a timeout, a signal, or a ring of the [`GateBell`] (also one that
    /// rang while this process was not waiting: `exits_seen` is the count it last acted on).
    pub(crate) fn wait(
        &self,
        word: &AtomicU32,
        seen: u32,
        exits_seen: &Cell<u32>,
        timeout: Duration,
    ) -> bool {
        if word.load(Ordering::SeqCst) != seen {
            return true;
        }
        let exits = self.page().exits.load(Ordering::SeqCst);
        if exits != exits_seen.get() {
            exits_seen.set(exits);
            return false;
        }
        crate::futex::futex_wait(word, seen, timeout);
        word.load(Ordering::SeqCst) != seen
    }

    fn wake(word: &AtomicU32, count: u32) {
        crate::futex::futex_wake(word, count);
    }

    /// A vehicle published a state.
    pub(crate) fn state_arrived(&self) {
        let g = self.page();
        let c = g.arrived.fetch_add(1, Ordering::SeqCst).wrapping_add(1);
        if c.wrapping_sub(g.base.load(Ordering::SeqCst)) >= g.expected.load(Ordering::SeqCst) {
            Self::wake(&g.arrived, 1);
        }
    }

    /// The coordinator is about to publish a command addressed to `expected` vehicles.
    pub(crate) fn arm(&self, expected: u32) {
        let g = self.page();
        g.expected.store(u32::MAX, Ordering::SeqCst);
        g.base
            .store(g.arrived.load(Ordering::SeqCst), Ordering::SeqCst);
        g.expected.store(expected, Ordering::SeqCst);
    }

    /// The coordinator published a command.
    pub(crate) fn command_published(&self) {
        let g = self.page();
        g.command.fetch_add(1, Ordering::SeqCst);
        Self::wake(&g.command, WAKE_ALL);
    }
}

/// The launcher's hold on a run's gate: [`GateBell::ring`] when a child exits wakes every
/// process waiting at the gate to check its peers' liveness at once (a pidfd poll), so a death
/// is noticed within a wake-up instead of an idle timeout (`child::idle_timeout`, kept long
/// because short timeouts cost a timer reprogramming per wait).
pub struct GateBell {
    gate: Gate,
}

impl GateBell {
    /// Maps (creating if needed) the gate of the namespace.
    pub fn open(ns: &IpcNamespace) -> Result<Self, ProtocolError> {
        Ok(Self {
            gate: Gate::open(ns, 0)?,
        })
    }

    /// A child exited: count it and wake every waiter (they see no news, and check liveness).
    pub fn ring(&self) {
        let g = self.gate.page();
        g.exits.fetch_add(1, Ordering::SeqCst);
        Gate::wake(&g.arrived, WAKE_ALL);
        Gate::wake(&g.command, WAKE_ALL);
    }
}
