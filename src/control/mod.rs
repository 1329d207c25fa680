//! Control of transport direction and velocity (the paper's Sections 4.3 and 5): the lookup that
//! turns a velocity map into a control law, the feed-forward controller that applies it, and the
//! time-varying scenarios that exercise both on the CPU reference integrator.
//!
//! See docs/CONTROL.md for the method and the file formats.

pub mod controller;
pub mod error;
pub mod law;
pub mod lookup;
pub mod pchip;
pub mod plots;
pub mod regression;
pub mod report;
pub mod scenario;
pub mod schedule;
