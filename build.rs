// Empty: it exists so that [build-dependencies] can unify syn's host features (Cargo.toml).
fn main() {}
