//! What the protocol is: the version of its message layouts and the largest fleet it
//! addresses.

/// Version of the message layouts (`super::messages`); a peer with another version is
/// refused.
pub const PROTOCOL_VERSION: u32 = 4;

/// Largest fleet the protocol addresses: a bound on what a hostile or mistyped N can make a
/// process allocate (the gate's words, the command board's entries), far above what a machine
/// runs (the machine's own limits are planned first: `shoal_ipc::capacity`).
pub const MAX_VEHICLES: usize = 1 << 16;
