//! strapcal: the calibration station (configuration, orchestration, storage, HTTP, CLI).
