//! `proto_decode`: see `magec_fuzz::proto_decode` (fuzz/src/lib.rs) for what
//! is checked.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = magec_fuzz::proto_decode(data);
});
