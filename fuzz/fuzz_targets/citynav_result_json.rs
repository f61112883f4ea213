#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| lguvi_core::fuzzing::citynav_result_json(data));
