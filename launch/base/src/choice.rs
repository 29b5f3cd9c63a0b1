//! [`Choice`]: a closed set of named values a user picks by name (`--mode lockstep`,
//! `--pin spread`), each with the text that says what it means. Front ends (the command
//! line's parser and help, the Python package) list, parse and explain them from this one
//! definition.

/// A closed set of values, each with a name a user types and a line that explains it.
pub trait Choice: Copy + Eq + Sized + Send + Sync + 'static {
    /// Every value, in the order a front end lists them.
    const ALL: &'static [Self];

    /// Its name, as a user types it.
    fn name(self) -> &'static str;

    /// What it means (for `--help`).
    fn about(self) -> &'static str;

    /// The value called `name`, if one is.
    fn named(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|c| c.name() == name)
    }

    /// The names, comma-separated (for an error that lists what is accepted).
    fn names() -> String {
        Self::ALL
            .iter()
            .map(|c| c.name())
            .collect::<Vec<_>>()
            .join(", ")
    }
}
