//! The integration tests, in one binary (issue 24: one link of the library and its dependencies
//! instead of one per file). Each module is one former `tests/NAME.rs`; run one with
//! `cargo test --release --test it NAME::`. The GPU tests are modules here too, so that they run
//! beside the CPU tests instead of one binary after another (`scripts/device-check.sh` carries
//! this binary and runs their modules), and so are the CPU-lane equality tests (`cpu_lanes`, with
//! their ignored benchmarks: `cargo test --release --test it -- --ignored cpu_lanes::NAME`). The
//! fuzzer stays a binary of its own: its bounded allocator would apply to everything here.

#[path = "../common/mod.rs"]
mod common;
#[path = "../control_common/mod.rs"]
mod control_common;

mod averaging;
mod bad_input;
mod check;
mod compare;
mod control_controller;
mod control_fits;
mod control_law;
mod control_lookup;
mod conveying;
mod cpu_lanes;
mod design_axes;
mod durability;
mod ensemble;
mod ensemble_compare;
mod ensemble_figures;
mod frf;
mod golden;
mod gpu;
mod gpu_bench;
mod gpu_prescribed;
mod gpu_probe;
mod input_limits;
mod layers;
mod modes;
mod optimize;
mod ownership;
mod params;
mod physics;
mod report;
mod resume;
mod scale;
mod scenario;
mod scripts_quote;
mod shards;
mod simulate;
mod slurm;
mod study;
