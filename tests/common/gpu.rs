//! The one GPU harness of the GPU tests (the modules gpu, gpu_probe, gpu_prescribed and
//! gpu_bench of tests/it, and the study tests that need an adapter): one engine per binary.
//!
//! One rule, for every test:
//! - no adapter: the test fails under `VIBROMAP_REQUIRE_GPU=1` (CI, the device check), else it
//!   passes after one line on stderr, "skipping: <reason>";
//! - no `SHADER_F64`: the f64 part fails under `VIBROMAP_REQUIRE_GPU_F64=1`, else it is skipped
//!   after one line on stderr, "skipping f64: <adapter> has no SHADER_F64". A required adapter
//!   does not by itself require f64.
//!
//! Any Vulkan driver will do; Mesa's lavapipe (llvmpipe, a CPU implementation) has f64.
#![allow(dead_code)]

use std::sync::OnceLock;
use vibromap::engine::gpu::{GpuEngine, Precision};

/// Whether environment variable `key` is "1".
pub fn env_is_one(key: &str) -> bool {
    std::env::var(key).map(|v| v == "1").unwrap_or(false)
}

/// A GPU engine of its own, for a test that changes the engine's settings; None (after one line
/// on stderr) where there is no adapter and none is required.
pub fn new_engine() -> Option<GpuEngine> {
    match GpuEngine::new() {
        Ok(e) => Some(e),
        Err(err) => {
            if env_is_one("VIBROMAP_REQUIRE_GPU") {
                panic!("VIBROMAP_REQUIRE_GPU=1 but no GPU engine: {err}");
            }
            eprintln!("skipping: {err}");
            None
        }
    }
}

/// The binary's engine, opened once (its pipelines are compiled once); None as [`new_engine`].
pub fn engine() -> Option<&'static GpuEngine> {
    static ENGINE: OnceLock<Option<GpuEngine>> = OnceLock::new();
    ENGINE
        .get_or_init(|| {
            let e = new_engine()?;
            eprintln!(
                "GPU adapter: {} (f64: {})",
                e.adapter_name(),
                e.supports_f64()
            );
            Some(e)
        })
        .as_ref()
}

/// Whether `e` runs the f64 kernel; false (after one line on stderr) where it cannot and f64 is
/// not required, a failure where `VIBROMAP_REQUIRE_GPU_F64=1`.
pub fn has_f64(e: &GpuEngine) -> bool {
    if e.supports_f64() {
        return true;
    }
    if env_is_one("VIBROMAP_REQUIRE_GPU_F64") {
        panic!(
            "VIBROMAP_REQUIRE_GPU_F64=1 but {} lacks SHADER_F64",
            e.adapter_name()
        );
    }
    eprintln!("skipping f64: {} has no SHADER_F64", e.adapter_name());
    false
}

/// The precisions `e` runs: f32, and f64 where [`has_f64`].
pub fn precisions(e: &GpuEngine) -> Vec<Precision> {
    if has_f64(e) {
        vec![Precision::F32, Precision::F64]
    } else {
        vec![Precision::F32]
    }
}
