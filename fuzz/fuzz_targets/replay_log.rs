//! `replay_log`: see `magec_fuzz::replay_log` (fuzz/src/lib.rs) for what is checked.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = magec_fuzz::replay_log(data);
});
