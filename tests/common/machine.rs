//! The one asymmetric machine of the tests: every coupling of the body switched on, so that a
//! swapped or dropped term cannot pass. Used by the linear tests (modes, FRF) and by the GPU
//! twin tests, which include this file by path.
#![allow(dead_code)]

use vibromap::model::Params;

/// Switch on every asymmetric term of `p`'s body and eliminators, keeping its feed: trough
/// height h ≠ 0 and hitch height H ≠ 0 (α couples to x), unequal supports l1 ≠ l2 (α couples to
/// y), an anisotropic suspension (no two modes coincide), eliminator angles other than 45°/135° (30°, 140°)
/// and unequal eliminator masses.
pub fn make_asymmetric(p: &mut Params) {
    p.body.trough_height = 0.08;
    p.body.hitch_height = 0.12;
    p.body.support_left = 0.45;
    p.body.support_right = 0.6;
    p.body.k_y = 90_000.0;
    p.body.b_y = 70.0;
    p.eliminators.beta1_deg = 30.0;
    p.eliminators.beta2_deg = 140.0;
    p.eliminators.m2 = 15.0;
}

/// The default machine made asymmetric by [`make_asymmetric`].
pub fn asymmetric() -> Params {
    let mut p = Params::default();
    make_asymmetric(&mut p);
    p.validate().expect("the asymmetric machine is valid");
    p
}
