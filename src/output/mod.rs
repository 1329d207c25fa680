//! Output: CSV, manifests and plots (being written).
