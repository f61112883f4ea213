//! lguvi-core's integration tests (one binary; each module covers one area).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod conformance;
mod fuzz_corpus;
mod import_cycles;
mod loader;
mod properties;
mod zones;
