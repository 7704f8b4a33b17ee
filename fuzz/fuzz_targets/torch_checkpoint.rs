#![no_main]
use gtpcl_fuzzing::Target;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| Target::TorchCheckpoint.run(data));
