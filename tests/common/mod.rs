//! Helpers shared by the integration tests that drive the `vibromap` binary.

use std::path::Path;
use std::process::{Command, Output};

/// Run the binary in `dir` with `args` and extra environment variables.
pub fn vibromap(args: &[&str], dir: &Path, env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vibromap"));
    c.args(args).current_dir(dir);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

/// Environment that hides every Vulkan driver, so that no adapter can be found.
#[allow(dead_code)]
pub const NO_GPU: [(&str, &str); 2] = [
    ("VK_ICD_FILENAMES", "/nonexistent.json"),
    ("VK_DRIVER_FILES", "/nonexistent.json"),
];
