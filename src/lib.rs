//! vibromap: maps the behaviour of a two-way reversible vibratory conveyor (see README.md).

pub mod cli;
pub mod control;
pub mod conveying_theory;
pub mod engine;
pub mod linear;
pub mod model;
pub mod optimize;
pub mod output;
pub mod rng;
pub mod study;
