//! [`Divergence`]: where a replay of a realtime run (`shoal replay`) stopped matching its
//! record: which process, at which step or tick, and what differed.

/// A replay that no longer reproduces its record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the replay diverged from the record: {process} at {at}: {what}")]
pub struct Divergence {
    /// The process: `vehicle 2 (incarnation 1)`, `the coordinator (incarnation 0)`.
    pub process: String,
    /// Where: `step 1234 (t = 12.34 s)`, `tick 1200 (t = 12 s)`.
    pub at: String,
    /// What differed.
    pub what: String,
}

impl Divergence {
    /// A divergence of `process` at step (or tick) `k`, simulated time `t_s`.
    pub fn at_step(process: String, word: &str, k: u64, t_s: f64, what: String) -> Self {
        Self {
            process,
            at: format!("{word} {k} (t = {t_s} s)"),
            what,
        }
    }
}
