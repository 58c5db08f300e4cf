//! Experiment TOML parsing: any text either plans within the limits or is
//! refused with an error naming what is wrong. Never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use master::experiment::{ExperimentSpec, MAX_RUNS};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match ExperimentSpec::parse(text) {
        Ok(spec) => {
            let plans = spec.plan().expect("a parsed spec plans");
            assert!(!plans.is_empty() && plans.len() <= MAX_RUNS);
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
});
