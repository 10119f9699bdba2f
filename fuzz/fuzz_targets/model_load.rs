//! `model_load`: see `magec_fuzz::model_load` (fuzz/src/lib.rs) for what is
//! checked.
//!
//! **Panics are crashes**, as on the robot: the onboard build has `panic =
//! "abort"`, so a panic inside tract that the loader's `catch_unwind` guard
//! would catch in an unwinding build still kills the agent there.
//! libfuzzer-sys's `LLVMFuzzerInitialize` installs a panic hook that aborts
//! the process on *any* panic, caught or not, and by default this target
//! keeps it: every panic is a crash libFuzzer saves. Build with `-O`
//! (`cargo fuzz build -O`: no debug assertions or overflow checks, like the
//! onboard profile) for the robot's semantics exactly; the default build's
//! overflow checks also report arithmetic that the onboard build wraps.
//!
//! `MAGEC_FUZZ_COUNT_PANICS=1` is the exploring mode: the hook is replaced
//! by one that counts panics by location (printing the first of each with a
//! backtrace) and does not abort, so one run finds every panicking place
//! instead of stopping at the first. A panic that escapes the target still
//! ends the run (libfuzzer-sys's `LLVMFuzzerTestOneInput` wrapper catches it
//! and aborts). The counts are printed when the process exits, and every
//! tenth panic the running total; with `MAGEC_FUZZ_PANIC_DIR=<dir>` the
//! first input to panic at each new location is written there.
#![no_main]

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};

use libfuzzer_sys::fuzz_target;

/// Caught panics by location: (count, first message).
static PANICS: Mutex<BTreeMap<String, (u64, String)>> = Mutex::new(BTreeMap::new());

thread_local! {
    /// The input being run, kept only when `MAGEC_FUZZ_PANIC_DIR` names a
    /// directory: the first input to panic at each new location is written
    /// there (`panic-<k>.onnx`), to become a regression file.
    static INPUT: RefCell<Vec<u8>> = const { RefCell::new(Vec::new()) };
}

fn panic_dir() -> Option<&'static PathBuf> {
    static DIR: OnceLock<Option<PathBuf>> = OnceLock::new();
    DIR.get_or_init(|| std::env::var_os("MAGEC_FUZZ_PANIC_DIR").map(PathBuf::from))
        .as_ref()
}

/// Keeps libfuzzer-sys's aborting hook unless `MAGEC_FUZZ_COUNT_PANICS=1`.
fn init() {
    if std::env::var_os("MAGEC_FUZZ_COUNT_PANICS").is_some_and(|v| v == "1") {
        install_counting_hook();
    }
}

fn install_counting_hook() {
    // Drops libfuzzer-sys's aborting hook.
    let _ = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let location = info
            .location()
            .map_or_else(|| "?".to_string(), |l| format!("{}:{}", l.file(), l.line()));
        let payload = info.payload();
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(no message)".to_string());
        let Ok(mut panics) = PANICS.lock() else {
            return;
        };
        let entry = panics
            .entry(location.clone())
            .or_insert((0, message.clone()));
        entry.0 += 1;
        let first = entry.0 == 1;
        let total: u64 = panics.values().map(|(n, _)| n).sum();
        if first {
            eprintln!(
                "model_load: panic #{total} (new location) at {location}: {message} \
                 [the run goes on if the loader's guard caught it]\n{}",
                std::backtrace::Backtrace::force_capture()
            );
            if let Some(dir) = panic_dir() {
                let path = dir.join(format!("panic-{}.onnx", panics.len()));
                let written = INPUT.with_borrow(|input| std::fs::write(&path, input));
                eprintln!(
                    "model_load: input written to {} ({written:?})",
                    path.display()
                );
            }
        } else if total.is_multiple_of(10) {
            eprintln!("model_load: {total} panics so far");
        }
    }));
    unsafe { libc::atexit(report) };
}

extern "C" fn report() {
    let Ok(panics) = PANICS.lock() else {
        return;
    };
    let total: u64 = panics.values().map(|(n, _)| n).sum();
    eprintln!(
        "model_load: {total} panics caught in {} locations",
        panics.len()
    );
    for (location, (count, message)) in panics.iter() {
        eprintln!("model_load:   {count:>8} × {location}: {message}");
    }
}

fuzz_target!(init: init(), |data: &[u8]| {
    if panic_dir().is_some() {
        INPUT.with_borrow_mut(|input| {
            input.clear();
            input.extend_from_slice(data);
        });
    }
    let _ = magec_fuzz::model_load(data);
});
