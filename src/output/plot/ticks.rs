//! Ticks, shared by the plotters figures and the hand-drawn ones of the report: where a linear
//! axis puts its ticks ([`nice_ticks`], for figures plotters does not lay out), and the labels:
//! a linear axis gets as many decimals as its range needs, a log10 axis reads as plain numbers.

/// Tick labels of a linear axis spanning `range`: as many decimals as a tenth of the range needs,
/// and no "-0" from a tick that is zero up to round-off.
pub fn tick_formatter(range: f64) -> impl Fn(&f64) -> String {
    let step = range.abs() / 10.0;
    let decimals = if step > 0.0 && step.is_finite() {
        (-step.log10()).ceil().clamp(0.0, 12.0) as usize
    } else {
        1
    };
    move |v: &f64| {
        let s = format!("{v:.decimals$}");
        if s.trim_start_matches('-')
            .chars()
            .all(|c| c == '0' || c == '.')
        {
            s.trim_start_matches('-').to_string()
        } else {
            s
        }
    }
}

/// Tick labels of a log10 axis (the axis carries log10 of the value): decades from 0.001 to 1000
/// in plain notation, further ones as 1e-5, ticks between decades with one significant digit.
pub fn log_tick(v: &f64) -> String {
    let value = 10f64.powf(*v);
    let decade = v.round();
    if (v - decade).abs() < 1e-9 {
        match decade as i64 {
            d @ -3..=-1 => format!("{:.*}", (-d) as usize, value),
            d @ 0..=3 => format!("{}", 10i64.pow(d as u32)),
            d => format!("1e{d}"),
        }
    } else {
        format!("{value:.0e}")
    }
}

/// Ticks at 1, 2 or 5 × 10^k inside [lo, hi], the step chosen so there are about `target` of
/// them (at least two for any finite range wider than zero). Empty for a degenerate or
/// non-finite range.
pub fn nice_ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite() && hi > lo) {
        return Vec::new();
    }
    let raw = (hi - lo) / target.max(1) as f64;
    let decade = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * decade)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * decade);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    // Multiplying the index (not accumulating the step) keeps 0.1 × 3 from drifting off 0.3 by
    // more than one rounding, so labels and positions agree.
    (first..=last).map(|k| k as f64 * step).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ticks_have_the_decimals_the_range_needs() {
        let f = tick_formatter(0.26);
        assert_eq!(f(&0.05), "0.05");
        assert_eq!(f(&-1e-17), "0.00");
        assert_eq!(tick_formatter(190.0)(&120.0), "120");
        // A tenth of 0.009 needs four decimals; a degenerate range still formats.
        assert_eq!(tick_formatter(0.009)(&0.0012), "0.0012");
        assert_eq!(tick_formatter(0.0)(&2.25), "2.2");
        assert_eq!(tick_formatter(f64::NAN)(&-0.04), "0.0");
    }

    #[test]
    fn nice_ticks_fall_on_round_numbers_inside_the_range() {
        assert_eq!(
            nice_ticks(0.0, 10.0, 5),
            vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
        );
        assert_eq!(
            nice_ticks(130.5, 140.5, 5),
            vec![132.0, 134.0, 136.0, 138.0, 140.0]
        );
        let t = nice_ticks(-0.26, 0.31, 6);
        assert_eq!(t.len(), 6, "{t:?}");
        assert!(
            (t[0] + 0.2).abs() < 1e-12 && (t[5] - 0.3).abs() < 1e-12,
            "{t:?}"
        );
        assert!(nice_ticks(1.0, 1.0, 5).is_empty());
        assert!(nice_ticks(0.0, f64::NAN, 5).is_empty());
        // A narrow range far from zero still gets ticks inside it.
        let t = nice_ticks(9.95, 10.05, 4);
        assert!(
            t.len() >= 2 && t.iter().all(|&v| (9.95..=10.05).contains(&v)),
            "{t:?}"
        );
    }

    #[test]
    fn log_ticks_read_as_numbers() {
        assert_eq!(log_tick(&0.0), "1");
        assert_eq!(log_tick(&2.0), "100");
        assert_eq!(log_tick(&-3.0), "0.001");
        assert_eq!(log_tick(&-1.0), "0.1");
        assert_eq!(log_tick(&-5.0), "1e-5");
        assert_eq!(log_tick(&4.0), "1e4");
        assert_eq!(log_tick(&0.5), "3e0");
    }
}
