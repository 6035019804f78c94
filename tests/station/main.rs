//! Whole-station integration tests on the simulated block: one test binary, shared helpers.

mod allan_cli;
mod auth;
mod auth_cli;
mod board_state;
mod campaign;
mod cli;
mod concurrent;
mod faults;
mod fit_plausibility;
mod fuzz_replay;
mod honesty;
mod http;
mod interop;
mod lifecycle;
mod noise;
mod noise_stream;
mod nvm;
mod nvm_views;
mod procedure;
mod run_lease;
mod sensor_csv;
mod sensor_segments;
mod sensor_sets;
mod sensors;
mod sensors_cli;
mod storage;
mod support;
mod terminal;
mod turning_motion;

/// Sample records shared by the storage and HTTP tests.
mod fixtures {
    use strapcal::storage::{
        ChannelCoefficientRecord, DeviceInfo, MeasurementRecord, NewCoefficientSet, NewRun,
        ReferenceRecord,
    };
    use strapcal_drivers::SerialNumber;

    pub fn serial(text: &str) -> SerialNumber {
        SerialNumber::parse(text).expect("test serial is valid")
    }

    pub fn device(serial_text: &str) -> DeviceInfo {
        DeviceInfo {
            serial: serial(serial_text),
            firmware_version: "1.4.2".into(),
            channel_names: vec!["ax".into(), "ay".into()],
            adc_bits: 24,
            adc_full_scale_v: 2.5,
        }
    }

    pub fn new_run(serial_text: &str, operator: &str) -> NewRun {
        NewRun {
            serial: serial(serial_text),
            procedure: "channels".into(),
            started_at: chrono::Utc::now(),
            station_id: "station-1".into(),
            operator: operator.into(),
            config_toml: "[station]\nid = \"station-1\"\n".into(),
            reference: ReferenceRecord {
                instrument: "Fluke 5730A #123".into(),
                certificate: "CERT-2026-001".into(),
                value_v: 1.0,
                u_v: 2e-6,
            },
            software_version: "0.1.0".into(),
            board: "serial:/dev/pts/3".into(),
        }
    }

    /// A two-channel set whose offsets are `offset_v` and `2 * offset_v`.
    pub fn coefficient_set(offset_v: f64, gain: f64) -> NewCoefficientSet {
        let channel = |index: u32, name: &str, offset_v: f64| ChannelCoefficientRecord {
            index,
            name: name.into(),
            offset_v,
            offset_u_v: 1.5e-6,
            gain,
            gain_u: 3e-6,
        };
        NewCoefficientSet {
            kind: "channel".into(),
            channels: vec![channel(0, "ax", offset_v), channel(1, "ay", 2.0 * offset_v)],
        }
    }

    pub fn measurement(name: &str, verdict: &str) -> MeasurementRecord {
        MeasurementRecord {
            step: "offset".into(),
            channel: Some("ax".into()),
            name: name.into(),
            value: 1.25e-4,
            unit: "V".into(),
            u: 1e-6,
            lower_limit: Some(-1e-3),
            upper_limit: Some(1e-3),
            verdict: Some(verdict.into()),
        }
    }
}
