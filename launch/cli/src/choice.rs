//! The command line's parser of a [`Choice`]: it accepts the names the library defines and
//! lists them, with what each means, in `--help`.

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use shoal::Choice;

/// A value parser for `T`'s names (`--mode lockstep`).
pub fn choice<T: Choice + Clone>() -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(
        T::ALL
            .iter()
            .map(|c| PossibleValue::new(c.name()).help(c.about())),
    )
    // The inner parser accepted only these names: every one maps to its value.
    .try_map(|name: String| {
        T::named(&name).ok_or_else(|| format!("`{name}`: not one of {}", T::names()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal::{Mode, Pin};

    #[derive(Debug, clap::Parser)]
    struct Probe {
        #[arg(long, value_parser = choice::<Mode>(), default_value_t = Mode::Lockstep)]
        mode: Mode,
        #[arg(long, value_parser = choice::<Pin>(), default_value_t = Pin::Auto)]
        pin: Pin,
    }

    #[test]
    fn every_name_parses_to_its_value_and_another_is_refused_listing_them() {
        use clap::Parser;
        for &m in Mode::ALL {
            let p = Probe::try_parse_from(["x", "--mode", m.name()]).unwrap();
            assert_eq!(p.mode, m);
        }
        let p = Probe::try_parse_from(["x"]).unwrap();
        assert_eq!((p.mode, p.pin), (Mode::Lockstep, Pin::Auto));
        let e = Probe::try_parse_from(["x", "--pin", "two-cpus"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("one-cpu") && e.contains("spread"), "{e}");
    }
}
