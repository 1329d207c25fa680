//! Tick labels, shared by the plotters figures and any hand-drawn one: a linear axis gets as
//! many decimals as its range needs, a log10 axis reads as plain numbers near 1.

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
