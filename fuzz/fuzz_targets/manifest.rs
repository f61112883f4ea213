#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| raco_runtime::fuzzing::manifest(data));
