#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| lguvi_core::fuzzing::mcap(data));
