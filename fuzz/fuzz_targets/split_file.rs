#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| lguvi_core::fuzzing::split_file(data));
