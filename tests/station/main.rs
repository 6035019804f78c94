//! Whole-station integration tests on the simulated block: one test binary, shared helpers.

mod cli;
mod concurrent;
mod faults;
mod honesty;
mod procedure;
mod support;
