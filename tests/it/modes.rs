//! Natural frequencies: the paper's simplified formulas against its printed numbers, the full
//! eigen-solution against its defining equations, the linear matrices against the nonlinear
//! model's forces, and the `modes --json` command.

use crate::common::machine::asymmetric;
use approx::{abs_diff_eq, assert_abs_diff_eq};
use nalgebra::{DMatrix, DVector};
use vibromap::linear::modes::{
    full_modes, linear_matrices, modal_report, omega3_simplified, Mat5, N,
};
use vibromap::model::body::{BodyConsts, BodyState, ALPHA, F1, F2, X, Y};
use vibromap::model::Params;

#[test]
fn simplified_formulas_reproduce_the_papers_numbers() {
    let r = modal_report(&Params::default());
    // The paper's (20), ascending; ω3 from (13) with the Nomenclature (MODEL.md §7), not 65.46.
    let want = [21.89, 21.90, 38.73, 142.18, 167.20];
    assert_eq!(r.simplified.len(), 5);
    for (s, w) in r.simplified.iter().zip(want) {
        assert!(
            abs_diff_eq!(s.omega, w, epsilon = 0.01),
            "{} {}: got {}, want {w}",
            s.label,
            s.formula,
            s.omega
        );
    }
    // (13), then √(k_f1/m1) and √(k_f2/m2).
    assert_abs_diff_eq!(omega3_simplified(&Params::default()), 38.73, epsilon = 0.01);
    assert_abs_diff_eq!(r.tuned[0], 157.08, epsilon = 0.01);
    assert_abs_diff_eq!(r.tuned[1], 133.52, epsilon = 0.01);
    assert_eq!(r.omega3_paper_printed, 65.46);
}

fn check_eigen(p: &Params) {
    let (m, k, _) = linear_matrices(p);
    let modes = full_modes(&m, &k);
    assert_eq!(modes.len(), N);
    let vs: Vec<DVector<f64>> = modes
        .iter()
        .map(|md| DVector::from_row_slice(&md.shape))
        .collect();
    let md = DMatrix::from_fn(N, N, |i, j| m[(i, j)]);
    let kd = DMatrix::from_fn(N, N, |i, j| k[(i, j)]);
    for (mode, v) in modes.iter().zip(&vs) {
        let w2 = mode.omega * mode.omega;
        let kv = &kd * v;
        let mv = &md * v;
        let residual = (&kv - &mv * w2).norm() / (kv.norm() + w2 * mv.norm());
        assert!(
            residual < 1e-12,
            "ω = {}: relative residual {residual:e}",
            mode.omega
        );
        assert!(mode.shape[mode.dominant] > 0.0);
    }
    for (i, vi) in vs.iter().enumerate() {
        for (j, vj) in vs.iter().enumerate() {
            let g = (vi.transpose() * &md * vj)[(0, 0)];
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((g - want).abs() < 1e-10, "vᵀMv[{i}][{j}] = {g}");
        }
    }
    assert!(
        modes.windows(2).all(|w| w[0].omega <= w[1].omega),
        "ascending"
    );
    // Independent invariant: Σ ω² = trace(M⁻¹K).
    let trace = (md.clone().try_inverse().unwrap() * &kd).trace();
    let sum: f64 = modes.iter().map(|m| m.omega * m.omega).sum();
    assert!(
        (sum - trace).abs() < 1e-9 * trace,
        "Σω² = {sum}, trace(M⁻¹K) = {trace}"
    );
}

#[test]
fn the_full_eigen_solution_satisfies_k_v_equals_omega_squared_m_v_with_m_orthonormal_shapes() {
    check_eigen(&Params::default());
    check_eigen(&asymmetric());
}

#[test]
fn linear_matrices_agree_with_the_nonlinear_model() {
    for p in [Params::default(), asymmetric()] {
        let body = BodyConsts::new(&p);
        let (m, k, c) = linear_matrices(&p);
        assert_eq!(m, m.transpose());
        assert_eq!(k, k.transpose());
        assert_eq!(c, c.transpose());
        let keep = [X, Y, ALPHA, F1, F2];
        // M is (4) without φ at any φ: the φ-dependent entries sit only in the deleted row and column.
        for phi in [0.0, 1.0, 2.5] {
            let full = body.mass_matrix(phi);
            assert_eq!(m, Mat5::from_fn(|i, j| full[keep[i]][keep[j]]));
        }
        let q = [0.013, -0.007, 0.021, 0.004, -0.009];
        let v = [0.3, 0.5, -0.2, -0.7, 0.9];
        let state = |q: [f64; 5], v: [f64; 5]| {
            let mut s = BodyState::default();
            for (i, &row) in keep.iter().enumerate() {
                s.q[row] = q[i];
                s.v[row] = v[i];
            }
            s
        };
        // −K q and −C v are the suspension and eliminator forces of (6).
        let kq = k * nalgebra::SVector::<f64, 5>::from(q);
        let cv = c * nalgebra::SVector::<f64, 5>::from(v);
        let spring = body.suspension_forces(&state(q, [0.0; 5]));
        let damper = body.suspension_forces(&state([0.0; 5], v));
        let elim_k = body.elim.forces([q[3], q[4]], [0.0, 0.0]);
        let elim_c = body.elim.forces([0.0, 0.0], [v[3], v[4]]);
        let want_k = [-spring[0], -spring[1], -spring[2], -elim_k[0], -elim_k[1]];
        let want_c = [-damper[0], -damper[1], -damper[2], -elim_c[0], -elim_c[1]];
        for i in 0..5 {
            assert!(
                (kq[i] - want_k[i]).abs() < 1e-9 * (1.0 + want_k[i].abs()),
                "K row {i}: {} vs {}",
                kq[i],
                want_k[i]
            );
            assert!(
                (cv[i] - want_c[i]).abs() < 1e-9 * (1.0 + want_c[i].abs()),
                "C row {i}: {} vs {}",
                cv[i],
                want_c[i]
            );
        }
        // ½ qᵀ K q is the model's potential energy (kinetic part zero at rest).
        let qv = nalgebra::SVector::<f64, 5>::from(q);
        let pot = 0.5 * (qv.transpose() * k * qv)[(0, 0)];
        let e = body.energy(&state(q, [0.0; 5]));
        assert!((pot - e).abs() < 1e-12 * e, "{pot} vs {e}");
    }
}

#[test]
fn full_eliminator_frequencies_are_close_to_the_simplified_ones() {
    // Observed with the Nomenclature: full 142.105 and 167.036 against (19)+ 142.185 and (18)+
    // 167.201, differences 0.08 and 0.17 rad/s. In these modes the eliminator swings on its own
    // spring against an almost still body, so the simplified model's differences (suspension k_x
    // instead of 2k_x, body mass m_r + m_other instead of m_r + m_w + m_other) shift them little.
    // 1 rad/s is six times the observed gap: it catches gross errors (a wrong eliminator mass or
    // stiffness, a factor 2 on k_f moves them by ≈ 40 %), not sub-rad/s details such as m_w in A;
    // those are pinned by the residual and matrix tests above.
    let r = modal_report(&Params::default());
    let full: Vec<f64> = r.full.iter().map(|m| m.omega).collect();
    for s in &r.simplified[3..] {
        let nearest = full
            .iter()
            .copied()
            .min_by(|a, b| (a - s.omega).abs().total_cmp(&(b - s.omega).abs()))
            .unwrap();
        assert!(
            (nearest - s.omega).abs() < 1.0,
            "{} = {} vs full {nearest}",
            s.label,
            s.omega
        );
    }
    // The two high modes are the eliminators' (dominant coordinates f2 and f1).
    assert_eq!(r.full[3].dominant_name(), "f2");
    assert_eq!(r.full[4].dominant_name(), "f1");
}

fn vibromap(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args(args)
        .output()
        .expect("run vibromap")
}

fn list(v: &serde_json::Value, key: &str) -> Vec<f64> {
    v[key]
        .as_array()
        .unwrap_or_else(|| panic!("`{key}` is a list"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn the_modes_json_command_returns_the_three_lists() {
    let out = vibromap(&["modes", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let tuned = list(&v, "tuned");
    let simplified = list(&v, "simplified");
    let full = list(&v, "full");
    assert_eq!((tuned.len(), simplified.len(), full.len()), (2, 5, 5));
    assert_abs_diff_eq!(tuned[0], 157.08, epsilon = 0.01);
    assert_abs_diff_eq!(tuned[1], 133.52, epsilon = 0.01);
    assert_abs_diff_eq!(simplified[2], 38.73, epsilon = 0.01);
    assert_abs_diff_eq!(simplified[4], 167.20, epsilon = 0.01);
    assert!(full.windows(2).all(|w| w[0] <= w[1]));
    assert_eq!(v["omega3_paper_printed"].as_f64(), Some(65.46));

    // A --config override reaches the analysis: a stiffer eliminator 1 raises its tuned frequency.
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("p.toml");
    std::fs::write(&cfg, "[eliminators]\nk_f1 = 500000.0\n").unwrap();
    let out = vibromap(&["modes", "--json", "--config", cfg.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_abs_diff_eq!(
        list(&v, "tuned")[0],
        (500_000.0f64 / 18.0).sqrt(),
        epsilon = 1e-9
    );

    let out = vibromap(&[
        "modes",
        "--config",
        dir.path().join("missing.toml").to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "a missing --config file is a usage error"
    );
}
