//! The fits a control law is made of, against hand computations: Fritsch–Carlson PCHIP (flat
//! pieces, extrema, unequal steps, the limited end slope) and the least-squares line.

use approx::{abs_diff_eq, assert_abs_diff_eq};
use vibromap::control::pchip::Pchip;
use vibromap::control::regression::LinearFit;

// Hand computation, equal steps h = 1, secants δ = (1, 0, 1): the interior knots touch a flat
// piece, so d1 = d2 = 0; the ends use d = ((2h0 + h1)δ0 − h0 δ1)/(h0 + h1) = 3/2.
// At x = 0.5: h10·d0 + h01·y1 = 0.125·1.5 + 0.5·1 = 0.6875; at 2.5: 0.5·1 + 0.5·2 − 0.125·1.5 = 1.3125.
#[test]
fn pchip_matches_hand_values_on_monotone_data_with_a_flat_piece() {
    let p = Pchip::new(&[0.0, 1.0, 2.0, 3.0], &[0.0, 1.0, 1.0, 2.0]).unwrap();
    assert_eq!(p.derivatives(), &[1.5, 0.0, 0.0, 1.5]);
    assert_abs_diff_eq!(p.eval(0.5), 0.6875, epsilon = 1e-15);
    assert!(
        abs_diff_eq!(p.eval(1.5), 1.0, epsilon = 1e-15),
        "flat piece stays flat: {}",
        p.eval(1.5)
    );
    assert_abs_diff_eq!(p.eval(2.5), 1.3125, epsilon = 1e-15);
    // Monotone data give a monotone curve.
    let mut prev = f64::NEG_INFINITY;
    for i in 0..=300 {
        let v = p.eval(i as f64 * 0.01);
        assert!(v >= prev - 1e-15, "not monotone at {}", i as f64 * 0.01);
        prev = v;
    }
}

// δ = (2, −1, 2): both interior knots are extrema, d1 = d2 = 0; ends (3·2 + 1)/2 = 3.5 each.
// x = 0.5: 0.125·3.5 + 0.5·2 = 1.4375; x = 1.5: (2 + 1)/2 = 1.5; x = 2.5: 0.5 + 1.5 − 0.4375 = 1.5625.
#[test]
fn pchip_matches_hand_values_on_non_monotone_data_without_overshoot() {
    let x = [0.0, 1.0, 2.0, 3.0];
    let y = [0.0, 2.0, 1.0, 3.0];
    let p = Pchip::new(&x, &y).unwrap();
    assert_eq!(p.derivatives(), &[3.5, 0.0, 0.0, 3.5]);
    assert_abs_diff_eq!(p.eval(0.5), 1.4375, epsilon = 1e-15);
    assert_abs_diff_eq!(p.eval(1.5), 1.5, epsilon = 1e-15);
    assert_abs_diff_eq!(p.eval(2.5), 1.5625, epsilon = 1e-15);
    for k in 0..3 {
        let (lo, hi) = (y[k].min(y[k + 1]), y[k].max(y[k + 1]));
        for i in 0..=100 {
            let v = p.eval(x[k] + i as f64 * 0.01);
            assert!(
                v >= lo - 1e-12 && v <= hi + 1e-12,
                "overshoot {v} outside [{lo}, {hi}] in interval {k}"
            );
        }
    }
}

// Unequal steps h = (1, 2), δ = (1, 1.5): w1 = 2h1 + h0 = 5, w2 = h1 + 2h0 = 4,
// d1 = 9 / (5/1 + 4/1.5) = 27/23; d0 = ((2 + 2)·1 − 1.5)/3 = 5/6; d2 = ((4 + 1)·1.5 − 2)/3 = 11/6.
// At x = 2 (s = 1/2 of [1, 3]): 2.5 + (27/23 − 11/6)/4 = 2.5 − 91/552.
#[test]
fn pchip_uses_the_weighted_harmonic_mean_on_unequal_steps() {
    let p = Pchip::new(&[0.0, 1.0, 3.0], &[0.0, 1.0, 4.0]).unwrap();
    let d = p.derivatives();
    assert!(
        abs_diff_eq!(d[0], 5.0 / 6.0, epsilon = 1e-15)
            && abs_diff_eq!(d[1], 27.0 / 23.0, epsilon = 1e-15)
            && abs_diff_eq!(d[2], 11.0 / 6.0, epsilon = 1e-15),
        "{d:?}"
    );
    assert_abs_diff_eq!(p.eval(2.0), 2.5 - 91.0 / 552.0, epsilon = 1e-14);
}

// δ = (1, −10): the three-point end value (3·1 + 10)/2 = 6.5 exceeds 3δ0 where the data turn,
// so it is limited to 3; at the other end ((2+1)(−10) − 1)/2 = −15.5 keeps its sign and is not limited
// (|−15.5| ≤ 30).
#[test]
fn pchip_limits_the_end_slope_where_the_data_turn() {
    let p = Pchip::new(&[0.0, 1.0, 2.0], &[0.0, 1.0, -9.0]).unwrap();
    assert_eq!(p.derivatives()[0], 3.0);
    assert_eq!(p.derivatives()[1], 0.0);
    assert_eq!(p.derivatives()[2], -15.5);
}

// x = (1, 2, 3), y = (1, 2, 2): slope Sxy/Sxx = 1/2, intercept 5/3 − 1 = 2/3; residuals
// (−1/6, 1/3, −1/6), SSE = 1/6, SST = 2/3, R² = 3/4.
#[test]
fn regression_matches_the_hand_fit() {
    let f = LinearFit::fit(&[1.0, 2.0, 3.0], &[1.0, 2.0, 2.0]).unwrap();
    assert!(
        abs_diff_eq!(f.slope, 0.5, epsilon = 1e-15)
            && abs_diff_eq!(f.intercept, 2.0 / 3.0, epsilon = 1e-15),
        "{f:?}"
    );
    assert_abs_diff_eq!(f.r_squared, 0.75, epsilon = 1e-14);
    assert_abs_diff_eq!(f.rms_residual, (1.0f64 / 18.0).sqrt(), epsilon = 1e-15);
    assert!(LinearFit::fit(&[2.0, 2.0], &[1.0, 3.0]).is_err());
}
