//! Bad parameter files are rejected with the offending key named, through the library and the CLI.

use std::process::Command;
use vibromap::model::params::ParamsError;
use vibromap::model::Params;

fn rejects(toml: &str, must_mention: &[&str]) {
    let err = Params::from_toml_str(toml)
        .expect_err(&format!("accepted bad parameters:\n{toml}"))
        .to_string();
    for m in must_mention {
        assert!(
            err.contains(m),
            "error for\n{toml}\nshould mention `{m}`, got: {err}"
        );
    }
}

#[test]
fn unknown_keys_are_rejected_with_their_name() {
    rejects("[feed]\nmas = 3.0\n", &["mas", "mass"]);
    rejects("[feeed]\nmass = 3.0\n", &["feeed"]);
    rejects("gravity = 9.81\nsun = 1\n", &["sun"]);
}

#[test]
fn wrong_types_are_rejected_with_the_key() {
    rejects("[feed]\nmass = \"heavy\"\n", &["mass", "line 2"]);
    rejects("[feed]\nlayers = 2.5\n", &["layers"]);
    rejects("[feed]\ncontact = \"glue\"\n", &["contact", "paper"]);
}

#[test]
fn non_physical_values_are_rejected_with_the_key_and_what_is_allowed() {
    rejects("[feed]\nmass = -1.0\n", &["feed.mass", ">= 0"]);
    rejects("[body]\nk_y = -75000.0\n", &["body.k_y", "> 0"]);
    rejects(
        "[feed]\nrestitution = 1.5\n",
        &["feed.restitution", "(0, 1]"],
    );
    rejects("[feed]\nrestitution = 0.0\n", &["feed.restitution"]);
    rejects("[feed]\nfriction = -0.1\n", &["feed.friction"]);
    rejects("[feed]\nlayers = 0\n", &["feed.layers", "at least 1"]);
    rejects("[feed]\nstiffness = nan\n", &["feed.stiffness", "finite"]);
    rejects("[eliminators]\nm2 = inf\n", &["eliminators.m2", "finite"]);
    rejects("[motor]\nbreakover_slip = 1.2\n", &["motor.breakover_slip"]);
}

#[test]
fn malformed_toml_names_line_and_column() {
    let err = Params::from_toml_str("[feed]\nmass = = 3\n").unwrap_err();
    assert!(matches!(err, ParamsError::Toml(_)), "{err:?}");
    let err = err.to_string();
    assert!(err.contains("line 2") && err.contains("column"), "{err}");
}

#[test]
fn the_cli_rejects_a_bad_config_with_exit_status_2_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[feed]\nmass = -5\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args([
            "simulate",
            "--t-settle",
            "0.01",
            "--t-average",
            "0.01",
            "--config",
        ])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("feed.mass"), "{stderr}");
    let missing = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args(["simulate", "--config", "/nonexistent/params.toml"])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/params.toml"));
}

#[test]
fn a_step_beyond_the_stability_limit_is_refused_with_a_step_that_would_do() {
    let out = Command::new(env!("CARGO_BIN_EXE_vibromap"))
        .args(["simulate", "--dt", "1e-3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("`dt`")
            && stderr.contains("stability limit")
            && stderr.contains("use dt <="),
        "{stderr}"
    );
}
