//! Helpers shared by the integration tests that drive the `vibromap` binary. Each test file
//! uses some of them, so the unused ones are allowed per file.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// The binary, to run in `dir` with `args` and extra environment variables.
pub fn command(args: &[&str], dir: &Path, env: &[(&str, &str)]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vibromap"));
    c.args(args).current_dir(dir);
    for (k, v) in env {
        c.env(k, v);
    }
    c
}

/// Run the binary in `dir` with `args` and extra environment variables.
pub fn vibromap(args: &[&str], dir: &Path, env: &[(&str, &str)]) -> Output {
    command(args, dir, env).output().unwrap()
}

/// Run the binary in `dir` with `args` in the test's own environment.
pub fn run(args: &[&str], dir: &Path) -> Output {
    vibromap(args, dir, &[])
}

/// Assert success, showing stderr otherwise.
pub fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "status {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Assert a refusal of bad input (exit status 2) whose stderr holds every string of `must`.
pub fn refused(o: &Output, must: &[&str]) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    for m in must {
        assert!(stderr.contains(m), "expected `{m}` in: {stderr}");
    }
    stderr
}

/// [`refused`], and the message is a single `error:` line.
pub fn refused_in_one_line(o: &Output, must: &[&str]) -> String {
    let stderr = refused(o, must);
    assert_eq!(
        stderr.lines().filter(|l| l.starts_with("error:")).count(),
        1,
        "one error line: {stderr}"
    );
    stderr
}

/// Whether a GPU engine starts here, by the one rule of `tests/common/gpu.rs`: with
/// VIBROMAP_REQUIRE_GPU=1 (CI) a missing one fails the test instead of skipping it.
pub fn gpu_available() -> bool {
    gpu::new_engine().is_some()
}

/// Environment that hides every Vulkan driver, so that no adapter can be found.
pub const NO_GPU: [(&str, &str); 2] = [
    ("VK_ICD_FILENAMES", "/nonexistent.json"),
    ("VK_DRIVER_FILES", "/nonexistent.json"),
];

/// Drop the journal's last chunk (and its results record), as a kill between writing a chunk
/// and journalling it would leave the directory.
pub fn forget_last_chunk(out: &Path) {
    let mut j = vibromap::study::record::journal::Journal::load(out)
        .unwrap()
        .unwrap();
    j.chunks.pop();
    j.results = None;
    j.outputs.clear();
    j.save(out).unwrap();
    j.rewrite_log(out).unwrap();
}

/// Poll `ready` every 10 ms until it holds; fail naming `what` after 30 s.
pub fn wait_for(what: &str, mut ready: impl FnMut() -> bool) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while !ready() {
        assert!(
            std::time::Instant::now() < deadline,
            "{what}: not within 30 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Send `signal` (e.g. "TERM", "INT") to a child process.
pub fn send_signal(child: &std::process::Child, signal: &str) {
    let status = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "kill -{signal} failed");
}

/// The tiny study most CLI tests run: 2 ω × 3 masses × 2 replicas, a few milliseconds each.
pub const TINY: &str = r#"
name = "tiny"
replicas = 2
dt = 1e-5
t_settle = 0.02
t_average = 0.02
contact = "spring-dashpot"
backend = "cpu"

[axes]
omega = [133.2, 138.0]
feed_mass = [10.0, 20.0, 30.0]
"#;

#[path = "machine.rs"]
pub mod machine;

#[path = "gpu.rs"]
pub mod gpu;
