//! The zero level set of a sampled field by marching squares: the reversal line of a velocity
//! map. Knows nothing of figures; the heat map draws its segments and a report can too.

/// Segments of the zero level set of `values[iy][ix]` sampled at (`xs[ix]`, `ys[iy]`), by marching
/// squares with linear interpolation along cell edges. A cell with a NaN corner contributes
/// nothing; v ≥ 0 counts as the positive side; saddle cells are resolved by the cell's mean.
pub fn zero_contour_segments(xs: &[f64], ys: &[f64], values: &[Vec<f64>]) -> Vec<[(f64, f64); 2]> {
    let mut out = Vec::new();
    if xs.len() < 2
        || ys.len() < 2
        || values.len() != ys.len()
        || values.iter().any(|r| r.len() != xs.len())
    {
        return out;
    }
    let cross =
        |(xa, ya, va): (f64, f64, f64), (xb, yb, vb): (f64, f64, f64)| -> Option<(f64, f64)> {
            if (va >= 0.0) == (vb >= 0.0) {
                return None;
            }
            let t = va / (va - vb);
            Some((xa + t * (xb - xa), ya + t * (yb - ya)))
        };
    for j in 0..ys.len() - 1 {
        for i in 0..xs.len() - 1 {
            let c00 = (xs[i], ys[j], values[j][i]);
            let c10 = (xs[i + 1], ys[j], values[j][i + 1]);
            let c11 = (xs[i + 1], ys[j + 1], values[j + 1][i + 1]);
            let c01 = (xs[i], ys[j + 1], values[j + 1][i]);
            if [c00, c10, c11, c01].iter().any(|c| !c.2.is_finite()) {
                continue;
            }
            // Edges in order around the cell: bottom, right, top, left.
            let e = [
                cross(c00, c10),
                cross(c10, c11),
                cross(c11, c01),
                cross(c01, c00),
            ];
            let hits: Vec<(f64, f64)> = e.iter().flatten().copied().collect();
            match hits.len() {
                2 => out.push([hits[0], hits[1]]),
                4 => {
                    let centre = 0.25 * (c00.2 + c10.2 + c11.2 + c01.2);
                    let (e0, e1, e2, e3) =
                        (e[0].unwrap(), e[1].unwrap(), e[2].unwrap(), e[3].unwrap());
                    if (centre >= 0.0) == (c00.2 >= 0.0) {
                        // c00 and c11 connect through the centre: cut off corners c10 and c01.
                        out.push([e0, e1]);
                        out.push([e2, e3]);
                    } else {
                        out.push([e3, e0]);
                        out.push([e1, e2]);
                    }
                }
                _ => {}
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_zero_contour_crosses_where_the_linear_interpolant_vanishes() {
        // v = x − 0.25 on a 3×2 grid: a vertical line at x = 0.25 through the first column of cells.
        let xs = [0.0, 1.0, 2.0];
        let ys = [0.0, 1.0];
        let values = vec![vec![-0.25, 0.75, 1.75], vec![-0.25, 0.75, 1.75]];
        let segs = zero_contour_segments(&xs, &ys, &values);
        assert_eq!(segs.len(), 1);
        for (x, y) in segs[0] {
            assert!((x - 0.25).abs() < 1e-12, "{x}");
            assert!(y == 0.0 || y == 1.0);
        }
        // A NaN corner removes that cell only.
        let with_nan = vec![vec![-0.25, 0.75, 1.75], vec![f64::NAN, 0.75, 1.75]];
        assert!(zero_contour_segments(&xs, &ys, &with_nan).is_empty());
        // A saddle gives two segments, each cutting off one corner.
        let saddle = vec![vec![1.0, -1.0], vec![-1.0, 1.0]];
        let segs = zero_contour_segments(&[0.0, 1.0], &[0.0, 1.0], &saddle);
        assert_eq!(segs.len(), 2);
        for s in &segs {
            for (x, y) in s {
                assert!(((x - 0.5).abs() < 1e-12) != ((y - 0.5).abs() < 1e-12));
            }
        }
    }

    #[test]
    fn a_circle_is_traced_by_closed_segments_on_it() {
        // v = r² − R² on a 21 × 21 grid over [−2, 2]², R = 0.97 so that no grid node lies on the
        // circle: every segment end lies on a cell edge close to the circle, and every end is
        // shared by exactly two segments (a closed curve).
        let c: Vec<f64> = (0..21).map(|i| -2.0 + 0.2 * i as f64).collect();
        let values: Vec<Vec<f64>> = c
            .iter()
            .map(|&y| c.iter().map(|&x| x * x + y * y - 0.97 * 0.97).collect())
            .collect();
        let segs = zero_contour_segments(&c, &c, &values);
        assert!(segs.len() > 20, "{} segments", segs.len());
        let ends: Vec<(f64, f64)> = segs.iter().flatten().copied().collect();
        for &(x, y) in &ends {
            let r = (x * x + y * y).sqrt();
            assert!((r - 0.97).abs() < 0.03, "({x}, {y}) has r = {r}");
        }
        let counts: Vec<usize> = ends
            .iter()
            .map(|a| {
                ends.iter()
                    .filter(|b| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9)
                    .count()
            })
            .collect();
        assert!(counts.iter().all(|&n| n == 2), "{counts:?}");
    }

    #[test]
    fn no_sign_change_or_a_malformed_field_gives_no_segments() {
        let xs = [0.0, 1.0];
        let ys = [0.0, 1.0];
        assert!(zero_contour_segments(&xs, &ys, &[vec![1.0, 2.0], vec![3.0, 4.0]]).is_empty());
        // A zero value counts as positive, so a field that only touches zero has no crossing.
        assert!(zero_contour_segments(&xs, &ys, &[vec![0.0, 1.0], vec![0.0, 1.0]]).is_empty());
        assert!(zero_contour_segments(&xs, &ys, &[vec![-1.0, 1.0]]).is_empty());
        assert!(zero_contour_segments(&[0.0], &ys, &[vec![-1.0], vec![1.0]]).is_empty());
    }
}
