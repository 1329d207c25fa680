//! Everything vibromap writes besides standard output: figures ([`plot`]), the results tables and
//! manifest of a study ([`results`]) and a study's figures ([`study_plots`]).

pub mod plot;
pub mod results;
pub mod study_plots;
