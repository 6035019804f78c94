//! Whole-station integration tests on the simulated block: one test binary, shared helpers.

mod allan_cli;
mod auth;
mod auth_cli;
mod board_state;
mod campaign;
mod certificate;
mod cli;
mod concurrent;
mod device_drift;
mod faults;
mod fit_plausibility;
mod fuzz_replay;
mod honesty;
mod http;
mod http_limits;
mod interop;
mod lifecycle;
mod model_image;
mod noise;
mod noise_stream;
mod nvm;
mod nvm_views;
mod panel;
mod populate;
mod procedure;
mod run_lease;
mod run_page;
mod sample_temperatures;
mod sensor_csv;
mod sensor_segments;
mod sensor_sets;
mod sensors;
mod sensors_cli;
mod storage;
mod support;
mod terminal;
mod thermal;
mod thermal_cli;
mod thermal_page;
mod thermal_ramp;
mod thermal_truth;
mod turning_motion;

/// Sample records shared by the storage and HTTP tests.
mod fixtures;
