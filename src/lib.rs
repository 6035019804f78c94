//! strapcal: the calibration station (configuration, orchestration, storage, HTTP, CLI).

pub mod http;
pub mod storage;
