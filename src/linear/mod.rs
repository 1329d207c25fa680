//! The linearised body without feed: its matrices, natural frequencies and mode shapes
//! ([`modes`]), its steady response to the rotating unbalance at constant speed ([`frf`](mod@frf)) and
//! the protocol's warm start built from that response ([`warm_start`]).
//! Everything here is frequency-domain linear algebra; nothing is time-stepped.

pub mod frf;
pub mod modes;
pub mod sampler;
pub mod warm_start;

pub use frf::{frf, FrfPoint};
pub use modes::{linear_matrices, modal_report, ModalReport, Mode, SimplifiedFrequency};
