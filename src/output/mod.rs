//! Everything vibromap writes besides standard output: the one atomic write ([`fs`]), figures ([`plot`]), the results tables and
//! manifest of a study ([`results`]), a study's figures ([`study_plots`]) and which files in an
//! output directory are vibromap's own ([`own`]).

pub mod fs;
pub mod own;
pub mod plot;
pub mod results;
pub mod study_plots;
