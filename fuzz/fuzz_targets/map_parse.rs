//! `map_parse`: see `magec_fuzz::map_parse` (fuzz/src/lib.rs) for what is checked.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = magec_fuzz::map_parse(data);
});
