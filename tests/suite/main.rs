//! The integration tests, one binary: every file of this directory is a module of it.
//!
//! One binary instead of one per file: the test build links the crate and its dependencies
//! once instead of eighteen times, and the two test threads share all the tests, so a long
//! one no longer leaves a core idle at the end of its own file. Run one file's tests with
//! its module name as the filter: `cargo test --test suite interrupt::`.

mod common;

mod backend_suite;
mod bench_cli;
mod cli;
mod eos;
mod f32_accuracy;
mod fuzz_regressions;
mod identified_predictor;
mod identified_study;
mod identify;
mod interrupt;
mod nastran;
mod pipeline;
mod scenario_export;
mod spectrum;
mod study;
mod validate;
mod walkthrough;
mod wheels;
