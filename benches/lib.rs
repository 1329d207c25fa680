//! Nothing: the package exists for its benches (`cpu_step.rs`); cargo wants a library or binary
//! target beside them.
