//! [`text`]: a text built by `write!`/`writeln!` into a `String`, its writes checked with `?`
//! as any writer's are; only this one place knows that writing into a `String` cannot fail.

/// The text `write` builds: a function that writes into a `String` and says, with its
/// `fmt::Result`, whether every write went through (into a `String`, every one does).
pub fn text(write: impl FnOnce(&mut String) -> std::fmt::Result) -> String {
    let mut s = String::new();
    // A `String`'s `fmt::Write` never fails, and neither do the `Display` impls written
    // here (they write numbers and strings): there is no error to handle.
    let _ = write(&mut s);
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fmt::Write as _;

    #[test]
    fn a_text_is_what_its_writes_wrote_in_order() {
        let t = text(|s| {
            writeln!(s, "a {}", 1)?;
            write!(s, "b")
        });
        assert_eq!(t, "a 1\nb");
    }
}
