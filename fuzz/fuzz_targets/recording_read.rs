//! `recording_read`: see `magec_fuzz::recording_read` (fuzz/src/lib.rs) for what is checked.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = magec_fuzz::recording_read(data);
});
