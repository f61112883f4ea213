//! Empty: this crate exists for its `Cargo.toml`, which enables in every build of the workspace the
//! union of the features its builds enable (see there), so that `make run`, `make setup` and
//! `make test` compile each dependency once and share one `target/`.
