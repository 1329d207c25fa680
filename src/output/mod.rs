//! Everything vibromap writes besides standard output, as formats that know nothing of studies:
//! the one atomic write ([`fs`]), figures ([`plot`]), the zero level set of a sampled field
//! ([`contour`]), the results tables ([`results`]), a self-contained HTML page ([`html`]) with
//! figures that show the value under the cursor ([`report_svg`]) and which files in an output
//! directory are vibromap's own ([`own`]). A layer below `study`: it imports
//! `engine` (statistics) and `linear`, never `study` (see docs/ARCHITECTURE.md, Layers).

pub mod attractor_match;
pub mod attractors;
pub mod branches;
pub mod contour;
pub mod error;
pub mod fs;
pub mod html;
pub mod own;
pub mod plot;
pub mod report_svg;
pub mod results;
pub mod table;
