//! Frequency response of the linear body: against an independent real solve, its peaks against
//! the natural frequencies, the Frahm eliminator's notch, and the `frf` command's files.

use crate::common::machine::asymmetric;
use nalgebra::{Complex, DMatrix, DVector};
use vibromap::linear::frf::frf;
use vibromap::linear::modes::{full_modes, linear_matrices, N};
use vibromap::model::body::BodyConsts;
use vibromap::model::Params;

/// q(t) = a cos ωt + b sin ωt solves M q̈ + C q̇ + K q = F_c cos ωt + F_s sin ωt iff
/// [K − ω²M, ωC; −ωC, K − ω²M] [a; b] = [F_c; F_s]. The force comes from the nonlinear model's
/// own unbalance term at φ = 0 (its cos ωt part) and φ = π/2 (its sin ωt part).
fn real_solve(p: &Params, omega: f64) -> (DVector<f64>, DVector<f64>) {
    let (m, k, c) = linear_matrices(p);
    let body = BodyConsts::new(p);
    let fc = body.unbalance_forces(0.0, 1.0, omega);
    let fs = body.unbalance_forces(1.0, 0.0, omega);
    let mut a = DMatrix::zeros(2 * N, 2 * N);
    for i in 0..N {
        for j in 0..N {
            let d = k[(i, j)] - omega * omega * m[(i, j)];
            a[(i, j)] = d;
            a[(i + N, j + N)] = d;
            a[(i, j + N)] = omega * c[(i, j)];
            a[(i + N, j)] = -omega * c[(i, j)];
        }
    }
    let mut rhs = DVector::zeros(2 * N);
    rhs[0] = fc[0];
    rhs[1] = fc[1];
    rhs[N] = fs[0];
    rhs[N + 1] = fs[1];
    let x = a.lu().solve(&rhs).expect("regular away from resonance");
    (x.rows(0, N).into_owned(), x.rows(N, N).into_owned())
}

#[test]
fn away_from_resonance_the_frf_matches_a_direct_real_solve() {
    for p in [Params::default(), asymmetric()] {
        let (m, k, _) = linear_matrices(&p);
        let natural: Vec<f64> = full_modes(&m, &k).iter().map(|m| m.omega).collect();
        let omegas: Vec<f64> = [12.0, 20.0, 40.0, 70.0, 90.0, 120.0, 140.0, 185.0, 400.0]
            .into_iter()
            .filter(|w| natural.iter().all(|n| (n - w).abs() > 5.0))
            .collect();
        assert!(omegas.len() >= 6);
        for pt in frf(&p, &omegas) {
            let (a, b) = real_solve(&p, pt.omega);
            let scale = (0..N).map(|i| a[i].hypot(b[i])).fold(0.0, f64::max);
            for i in 0..N {
                let want = a[i].hypot(b[i]);
                assert!(
                    (pt.amp[i] - want).abs() <= 1e-9 * scale,
                    "ω = {}, coordinate {i}: {} vs {want}",
                    pt.omega,
                    pt.amp[i]
                );
                // Re(X e^{iωt}) = a cos + b sin means X = a − i b.
                let z = pt.phasor[i] - Complex::new(a[i], -b[i]);
                assert!(z.norm() <= 1e-9 * scale, "ω = {}, phasor {i}", pt.omega);
            }
            // Principal axis from the orbit's covariance over one period.
            let sxx = a[0] * a[0] + b[0] * b[0];
            let syy = a[1] * a[1] + b[1] * b[1];
            let sxy = a[0] * a[1] + b[0] * b[1];
            let want = (0.5 * (2.0 * sxy).atan2(sxx - syy).to_degrees()).rem_euclid(180.0);
            let diff = (pt.vibration_angle_deg - want).abs();
            assert!(
                diff.min(180.0 - diff) < 1e-6,
                "ω = {}: angle {} vs {want}",
                pt.omega,
                pt.vibration_angle_deg
            );
            assert!((0.0..180.0).contains(&pt.vibration_angle_deg));
        }
    }
}

/// Strict local maxima of `v` above `floor`.
fn local_maxima(v: &[f64], floor: f64) -> Vec<usize> {
    (1..v.len() - 1)
        .filter(|&i| v[i] > v[i - 1] && v[i] >= v[i + 1] && v[i] > floor)
        .collect()
}

/// Peaks of every coordinate's amplitude on a grid of spacing `dw` over [10, 200] rad/s, each
/// with its distance to the nearest natural frequency, and which modes have a peak within `dw`.
/// Also: whether each mode is excited at all (the body translates in it) and its half-power
/// bandwidth vᵀCv (v mass-normalised).
struct PeakScan {
    omega: Vec<f64>,
    band: Vec<f64>,
    excited: Vec<bool>,
    /// (coordinate, ω of the peak, index of the nearest mode).
    peaks: Vec<(usize, f64, usize)>,
}

fn scan(p: &Params, dw: f64) -> PeakScan {
    let n = ((200.0 - 10.0) / dw).round() as usize;
    let grid: Vec<f64> = (0..=n).map(|i| 10.0 + dw * i as f64).collect();
    let (m, k, c) = linear_matrices(p);
    let modes = full_modes(&m, &k);
    let pts = frf(p, &grid);
    let band = modes
        .iter()
        .map(|md| {
            let v = nalgebra::SVector::<f64, N>::from(md.shape);
            (v.transpose() * c * v)[(0, 0)]
        })
        .collect();
    // The unbalance acts on x and y only, so a mode is excited iff the body translates in it.
    let excited = modes
        .iter()
        .map(|md| {
            md.shape[0].hypot(md.shape[1])
                > 1e-9 * md.shape.iter().fold(0.0f64, |a, x| a.max(x.abs()))
        })
        .collect();
    let omega: Vec<f64> = modes.iter().map(|m| m.omega).collect();
    let mut peaks = Vec::new();
    for coord in 0..N {
        let amp: Vec<f64> = pts.iter().map(|pt| pt.amp[coord]).collect();
        let top = amp.iter().copied().fold(0.0, f64::max);
        for i in local_maxima(&amp, 1e-9 * top) {
            let w = grid[i];
            let nearest = (0..omega.len())
                .min_by(|&a, &b| (omega[a] - w).abs().total_cmp(&(omega[b] - w).abs()))
                .unwrap();
            peaks.push((coord, w, nearest));
        }
    }
    PeakScan {
        omega,
        band,
        excited,
        peaks,
    }
}

#[test]
fn with_light_damping_amplitude_peaks_sit_at_the_natural_frequencies_within_the_grid_spacing() {
    // All dampers at 1/100 of the Nomenclature: every mode's bandwidth (≤ 0.03 rad/s) is below the
    // separation of the two suspension modes (0.027 rad/s apart by default), so each excited mode
    // has a peak of its own and the peak can move from ω_n by much less than the grid spacing.
    let dw = 0.005;
    for (name, mut p) in [("default", Params::default()), ("asymmetric", asymmetric())] {
        p.body.b_x /= 100.0;
        p.body.b_y /= 100.0;
        p.eliminators.b_f1 /= 100.0;
        p.eliminators.b_f2 /= 100.0;
        let s = scan(&p, dw);
        let mut found = vec![false; s.omega.len()];
        for &(coord, w, r) in &s.peaks {
            assert!(
                (w - s.omega[r]).abs() <= dw,
                "{name}: coordinate {coord} peaks at {w}, nearest mode {}",
                s.omega[r]
            );
            found[r] = true;
        }
        for r in 0..s.omega.len() {
            assert_eq!(
                found[r], s.excited[r],
                "{name}: mode {:.3} rad/s: peak {} but excited {}",
                s.omega[r], found[r], s.excited[r]
            );
        }
        assert_eq!(
            s.excited.iter().filter(|&&e| e).count(),
            if name == "default" { 4 } else { 5 }
        );
    }
}

#[test]
fn with_the_nomenclature_damping_peaks_stay_within_a_bandwidth_of_a_mode() {
    // The off-resonant modes add a background that shifts a 1 %-damped peak by a fraction of its
    // half-power bandwidth vᵀCv. Observed: by default up to 0.18 of it (x at 167.71 against
    // ω5 = 167.04, bandwidth 3.8 rad/s); in the asymmetric machine (tests/common/machine.rs) up to
    // 0.73 (y at 48.32 against the rotation mode at 47.08, bandwidth 1.70, a mode that barely
    // moves y). The two default
    // suspension modes (0.027 rad/s apart, bandwidth 0.62) merge into one peak.
    let dw = 0.01;
    for (name, p) in [("default", Params::default()), ("asymmetric", asymmetric())] {
        let s = scan(&p, dw);
        let mut found = vec![false; s.omega.len()];
        for &(coord, w, r) in &s.peaks {
            let d = (w - s.omega[r]).abs();
            println!(
                "{name}: coordinate {coord} peaks at {w:.2}, mode {:.3}, bandwidth {:.3}",
                s.omega[r], s.band[r]
            );
            assert!(
                d <= dw + s.band[r],
                "{name}: coordinate {coord} peaks at {w}, {d} from mode {}",
                s.omega[r]
            );
            found[r] = true;
        }
        for r in 0..s.omega.len() {
            // A mode that shares its peak with a neighbour inside its bandwidth need not have one.
            let merged =
                (0..s.omega.len()).any(|q| q != r && (s.omega[q] - s.omega[r]).abs() < s.band[r]);
            if s.excited[r] && !merged {
                assert!(
                    found[r],
                    "{name}: no peak at the excited mode {:.3}",
                    s.omega[r]
                );
            }
            if !s.excited[r] {
                assert!(
                    !found[r],
                    "{name}: a peak at the unexcited mode {:.3}",
                    s.omega[r]
                );
            }
        }
    }
}

/// |body displacement along (cos β, sin β)| at each speed.
fn along(p: &Params, beta_deg: f64, omegas: &[f64]) -> Vec<f64> {
    let (s, c) = beta_deg.to_radians().sin_cos();
    frf(p, omegas)
        .iter()
        .map(|pt| (pt.phasor[0] * c + pt.phasor[1] * s).norm())
        .collect()
}

#[test]
fn at_a_tuned_frequency_its_eliminator_stills_the_body_along_its_direction() {
    // Frahm: at ω = √(k_f/m) an undamped eliminator cancels the body's motion along its slide
    // exactly; its damper leaves a residue. Observed with the Nomenclature at √(k_f2/m2) = 133.52:
    // |d_u2| / |d_u1| = 0.23 (the damped eliminator's impedance ω m2 k_f2 / b_f2 = 1.5e7 N/m against
    // the body's −2.4e6 N/m, while eliminator 1 below its tuning adds mass along u1), and 0.17 of
    // the u2 motion with eliminator 2 locked to the body; at √(k_f1/m1) = 157.08 the same for
    // eliminator 1: 0.105 and 0.18.
    for (which, tol_default) in [(2usize, 0.3), (1, 0.3)] {
        let mut p = Params::default();
        let e = p.eliminators.clone();
        let (tuned, b_stilled, b_other) = if which == 2 {
            ((e.k_f2 / e.m2).sqrt(), e.beta2_deg, e.beta1_deg)
        } else {
            ((e.k_f1 / e.m1).sqrt(), e.beta1_deg, e.beta2_deg)
        };
        let ratio = |p: &Params| along(p, b_stilled, &[tuned])[0] / along(p, b_other, &[tuned])[0];
        let r_default = ratio(&p);
        println!("eliminator {which} at {tuned:.2} rad/s: |d_stilled|/|d_other| = {r_default:.3}");
        assert!(r_default < tol_default, "eliminator {which}: {r_default}");

        // Locking the eliminator (a stiff spring tuned far away) removes the notch.
        let mut locked = p.clone();
        if which == 2 {
            locked.eliminators.k_f2 = 1e12;
        } else {
            locked.eliminators.k_f1 = 1e12;
        }
        let suppression =
            along(&p, b_stilled, &[tuned])[0] / along(&locked, b_stilled, &[tuned])[0];
        println!("  against the locked eliminator: {suppression:.3}");
        assert!(
            suppression < 0.3,
            "eliminator {which}: only {suppression} of the locked motion"
        );

        // The body's motion along the slide is smallest near the tuned frequency; the damper moves
        // the minimum by a fraction of the eliminator's bandwidth b_f/m (observed 0.22 rad/s for
        // eliminator 2, bandwidth 2.8 rad/s).
        let grid: Vec<f64> = (0..=400).map(|i| tuned - 4.0 + 0.02 * i as f64).collect();
        let d = along(&p, b_stilled, &grid);
        let imin = (0..d.len()).min_by(|&a, &b| d[a].total_cmp(&d[b])).unwrap();
        let bandwidth = if which == 2 {
            e.b_f2 / e.m2
        } else {
            e.b_f1 / e.m1
        };
        println!("  minimum of |d_stilled| at {:.2} rad/s", grid[imin]);
        assert!(
            (grid[imin] - tuned).abs() < 0.25 * bandwidth,
            "eliminator {which}: minimum at {} not {tuned}",
            grid[imin]
        );

        // Without the eliminator's damper the cancellation is exact (up to round-off).
        if which == 2 {
            p.eliminators.b_f2 = 0.0;
        } else {
            p.eliminators.b_f1 = 0.0;
        }
        let r_undamped = ratio(&p);
        assert!(
            r_undamped < 1e-9,
            "eliminator {which} undamped: {r_undamped}"
        );
    }
}

#[test]
fn the_frf_command_writes_its_table_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("nested/frf");
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_vibromap"))
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&[
        "frf",
        "--from",
        "20",
        "--to",
        "180",
        "--steps",
        "37",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("frf.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("omega,amp_x,amp_y,amp_alpha,amp_f1,amp_f2,vibration_angle_deg")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 37);
    assert!(rows.iter().all(|r| r.len() == 7));
    assert_eq!((rows[0][0], rows[36][0]), (20.0, 180.0));
    // The table holds what the library computes at the same speed.
    let lib = &frf(&Params::default(), &[rows[10][0]])[0];
    for k in 0..5 {
        assert!((rows[10][k + 1] - lib.amp[k]).abs() <= 1e-12 * lib.amp[k].max(1e-300));
    }
    for f in ["frf.svg", "frf.png"] {
        let bytes = std::fs::read(out.join(f)).unwrap();
        assert!(bytes.len() > 1000, "{f} is {} bytes", bytes.len());
    }
    assert!(std::fs::read(out.join("frf.png"))
        .unwrap()
        .starts_with(b"\x89PNG"));
    assert!(std::fs::read_to_string(out.join("frf.svg"))
        .unwrap()
        .contains("<svg"));
    let names: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(
        names.len(),
        3,
        "only the three files, no temporaries: {names:?}"
    );

    for (args, flag) in [
        (vec!["--from", "0"], "--from"),
        (vec!["--from", "50", "--to", "40"], "--to"),
        (vec!["--steps", "1"], "--steps"),
    ] {
        let mut all = vec!["frf", "--out", out.to_str().unwrap()];
        all.extend(args);
        let o = run(&all);
        assert_eq!(o.status.code(), Some(2), "{all:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(flag),
            "{all:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
