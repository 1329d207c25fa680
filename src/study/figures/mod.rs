//! The analysis of a run's rows and its figures: the one streaming pass over the rows
//! (`assemble`), the design metrics (`designs`), the study figures (`plots`, `design_plots`, an
//! ensemble's `ensemble_plots`) and `vibromap plot`'s slices (`slice`). Reads the record (sums of what it streams), writes
//! nothing the record does not vouch for.

pub mod assemble;
pub mod design_plots;
pub mod designs;
pub mod ensemble_plots;
pub mod plots;
pub mod slice;
