//! strapcal: the calibration station (configuration, orchestration, storage, HTTP, CLI).
//!
//! Where a coefficient is computed, stored and served, in three hops:
//! `strapcal_procedures::channel` computes it, [`storage`] stores it, [`http`] serves it.
//! [`station`] wires boards (from `strapcal-drivers`) to procedures and storage.

pub mod auth;
pub mod certificate;
pub mod cli;
pub mod config;
pub mod csv_input;
pub mod http;
pub mod model_image;
pub mod noise_export;
pub mod noise_units;
pub mod panel;
pub mod report;
pub mod selector;
pub mod sensor_csv;
pub mod station;
pub mod storage;

/// The version stored with every run.
pub const SOFTWARE_VERSION: &str = concat!("strapcal ", env!("CARGO_PKG_VERSION"));
