//! Tick and number formatting for axes and legends: short, and never `0.30000000000000004`.

/// Formats a value with at most 3 significant digits, switching to exponent notation for very
/// small or large magnitudes.
pub(crate) fn fmt_num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.1e}");
        return s.replace(".0e", "e");
    }
    let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
    trim_decimals(format!("{v:.decimals$}"))
}

/// Formats a tick value on a linear axis spanning `span`: rounding noise near zero shows as 0,
/// and enough decimals are kept to tell neighbouring ticks apart (3 significant digits alone
/// would print ticks 100.02 and 100.04 both as 100).
pub(crate) fn fmt_tick(v: f64, span: f64) -> String {
    let span = span.abs();
    if span > 0.0 && v.abs() < 1e-9 * span {
        return "0".to_string();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) || span <= 0.0 {
        return fmt_num(v);
    }
    let sig = (2 - a.log10().floor() as i32).max(0);
    let step = (-(span / 10.0).log10().floor() as i32).max(0);
    let decimals = sig.max(step).min(12) as usize;
    trim_decimals(format!("{v:.decimals$}"))
}

/// Drops trailing zeros (and a trailing point) after a decimal point.
fn trim_decimals(s: String) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_have_at_most_three_significant_digits() {
        assert_eq!(fmt_num(1e-10), "1e-10");
        assert_eq!(fmt_num(0.5), "0.5");
        assert_eq!(fmt_num(250.0), "250");
        assert_eq!(fmt_num(-12.5), "-12.5");
        assert_eq!(fmt_num(0.0), "0");
        assert_eq!(fmt_num(123_456.0), "1.2e5");
        assert_eq!(fmt_num(1.23456), "1.23");
    }

    #[test]
    fn ticks_show_noise_near_zero_as_zero_and_tell_close_ticks_apart() {
        assert_eq!(fmt_tick(1e-14, 10.0), "0");
        assert_eq!(fmt_tick(0.30000000000000004, 1.0), "0.3");
        assert_eq!(fmt_tick(100.02, 0.1), "100.02");
        assert_eq!(fmt_tick(100.04, 0.1), "100.04");
        assert_eq!(fmt_tick(250.0, 500.0), "250");
        assert_eq!(fmt_tick(1e6, 2e6), "1e6");
    }
}
