//! Empty: the build script exists so that `[build-dependencies]` (syn, for the proc-macros' feature
//! set) is part of the host build.
fn main() {}
