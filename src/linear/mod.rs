//! Modal analysis and frequency response of the linearised body (being written).
