//! The linearised body without feed: its matrices, natural frequencies and mode shapes
//! ([`modes`]) and its steady response to the rotating unbalance at constant speed ([`frf`]).
//! Everything here is frequency-domain linear algebra; nothing is time-stepped.

pub mod frf;
pub mod modes;

pub use frf::{frf, FrfPoint};
pub use modes::{linear_matrices, modal_report, ModalReport, Mode, SimplifiedFrequency};
