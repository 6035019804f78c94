//! Unit tests of the block description (kept apart to keep `block.rs` readable).

use super::*;

fn sn(s: &str) -> SerialNumber {
    SerialNumber::parse(s).unwrap()
}

/// Found with the `block_toml` fuzz target's invariant: these descriptions were accepted,
/// and the simulated board then sent an IDENTITY the host drops as malformed.
#[test]
fn descriptions_whose_identity_the_host_refuses_are_refused() {
    let example = include_str!("../../../examples/block.toml");
    let long_firmware = format!("firmware_version = \"{}\"", "v".repeat(300));
    let cases = [
        (
            "max_sample_rate_hz = 4000",
            "max_sample_rate_hz = 0".to_owned(),
        ),
        ("name = \"ax\"", "name = \"a\\tx\"".to_owned()),
        ("firmware_version = \"sim-1.0.0\"", long_firmware),
    ];
    assert!(BlockSpec::from_toml(example).is_ok());
    for (from, to) in cases {
        assert!(example.contains(from), "{from}");
        let text = example.replacen(from, &to, 1);
        let error = BlockSpec::from_toml(&text).expect_err(&to);
        assert!(
            error.message().contains("IDENTITY would be refused"),
            "{error}"
        );
    }
}

#[test]
fn same_seed_same_block_other_seed_other_block() {
    assert_eq!(BlockSpec::random(7, sn("A")), BlockSpec::random(7, sn("A")));
    assert_ne!(
        BlockSpec::random(7, sn("A")).channels,
        BlockSpec::random(8, sn("A")).channels
    );
}

#[test]
fn seeded_draws_stay_within_datasheet_ranges() {
    for seed in 0..200 {
        let spec = BlockSpec::random(seed, sn("R"));
        spec.validate().unwrap();
        assert_eq!(spec.channels.len(), 8);
        for ch in &spec.channels {
            assert!(ch.adc_offset_v.abs() <= 1e-3 && ch.adc_gain_error.abs() <= 2e-3);
            match ch.sensor {
                SensorSpec::Accelerometer {
                    axis,
                    bias_g,
                    scale_error_ppm,
                    cross_axis,
                    ..
                } => {
                    assert!(bias_g.abs() <= 10e-3 && scale_error_ppm.abs() <= 100.0);
                    assert_eq!(cross_axis[axis.index()], 0.0);
                    assert!(cross_axis.iter().all(|c| c.abs() <= 1e-3));
                    assert!(cross_axis.iter().filter(|&&c| c != 0.0).count() == 2);
                }
                SensorSpec::Gyro {
                    axis,
                    bias_deg_h,
                    g_sensitivity_deg_h_per_g,
                    cross_axis,
                    ..
                } => {
                    assert!(bias_deg_h.abs() <= 45.0 && g_sensitivity_deg_h_per_g.abs() <= 5.0);
                    assert_eq!(cross_axis[axis.index()], 0.0);
                    assert!(cross_axis.iter().all(|c| c.abs() <= 1e-3));
                    assert!(cross_axis.iter().filter(|&&c| c != 0.0).count() == 2);
                }
                SensorSpec::Temperature { .. } => {}
            }
        }
        assert!((spec.reference.true_v - 10.0).abs() < 10.0 * 20e-6);
    }
}

#[test]
fn example_block_parses_and_round_trips() {
    let spec = BlockSpec::from_toml(include_str!("../../../examples/block.toml")).unwrap();
    assert_eq!(spec.serial.as_str(), "SB-EXAMPLE-01");
    assert_eq!(spec.channels.len(), 8);
    assert_eq!(BlockSpec::from_toml(&spec.to_toml()).unwrap(), spec);
}

#[test]
fn bad_descriptions_name_the_problem() {
    let base = include_str!("../../../examples/block.toml");
    let err = BlockSpec::from_toml(&base.replace("bits = 24", "bits = 40")).unwrap_err();
    assert!(err.to_string().contains("adc.bits"), "{err}");
    let err = BlockSpec::from_toml(&base.replace("noise_seed = 42", "noise_sed = 42")).unwrap_err();
    assert!(err.to_string().contains("noise_sed"), "{err}");
    let err = BlockSpec::from_toml(
        &base.replace("# saturate_channel = \"az\"", "saturate_channel = \"zz\""),
    )
    .unwrap_err();
    assert!(err.to_string().contains("zz"), "{err}");
}

#[test]
fn cross_axis_defaults_to_zero_and_must_be_zero_on_the_own_axis() {
    let base = include_str!("../../../examples/block.toml");
    let spec = BlockSpec::from_toml(base).unwrap();
    let SensorSpec::Accelerometer { cross_axis, .. } = spec.channels[1].sensor else {
        panic!("ay is an accelerometer")
    };
    assert_eq!(cross_axis, [0.0, 0.0, 0.0]);
    let gz = "axis = \"z\", bias_deg_h = 7.4";
    assert!(base.contains(gz));
    let ok = base.replace(gz, &format!("cross_axis = [1e-3, -2e-3, 0.0], {gz}"));
    let SensorSpec::Gyro { cross_axis, .. } = BlockSpec::from_toml(&ok).unwrap().channels[5].sensor
    else {
        panic!("gz is a gyro")
    };
    assert_eq!(cross_axis, [1e-3, -2e-3, 0.0]);
    let bad = base.replace(gz, &format!("cross_axis = [1e-3, 0.0, 5e-4], {gz}"));
    let err = BlockSpec::from_toml(&bad).unwrap_err();
    assert!(
        err.to_string().contains("channel gz") && err.to_string().contains("cross_axis"),
        "{err}"
    );
}

#[test]
fn resting_block_sees_one_g_on_z_and_earth_rate() {
    let spec = BlockSpec::random(3, sn("S"));
    let SensorSpec::Accelerometer {
        v_per_g,
        bias_g,
        scale_error_ppm,
        ..
    } = spec.channels[2].sensor
    else {
        panic!("az is an accelerometer")
    };
    let expected = v_per_g * ((1.0 + scale_error_ppm * 1e-6) + bias_g);
    assert!((spec.sensor_voltage_v(2) - expected).abs() < 1e-12);
    let SensorSpec::Gyro {
        v_per_deg_s,
        bias_deg_h,
        scale_error_ppm,
        cross_axis,
        ..
    } = spec.channels[4].sensor
    else {
        panic!("gy is a gyro")
    };
    // Y points west: no Earth rate along it, no g; the drift, and the Earth rate on X
    // (north) and Z (up) through the cross-axis sensitivity.
    let (sin, cos) = spec.environment.latitude_deg.to_radians().sin_cos();
    let cross_deg_s = (cross_axis[0] * cos + cross_axis[2] * sin) * EARTH_RATE_RAD_S.to_degrees();
    let expected = v_per_deg_s * (cross_deg_s + bias_deg_h / 3600.0);
    assert!(cross_deg_s != 0.0);
    assert!(
        (spec.sensor_voltage_v(4) - expected).abs() < 1e-12,
        "{scale_error_ppm}"
    );
}

/// FNV-1a over the codes of a few seeded blocks (golden values recorded before the thermal model).
fn golden_fingerprint(seed: u64, temperature_c: f64) -> u64 {
    fingerprint(seed, temperature_c, 0xFF)
}

/// FNV-1a over the codes of channels `mask` of a seeded block (6000 samples at 1 kHz, half
/// of them with four channels on the reference).
fn fingerprint(seed: u64, temperature_c: f64, mask: u32) -> u64 {
    use crate::board::InputSource;
    use crate::mock::SimDevice;
    use crate::protocol::Request;
    let mut spec = BlockSpec::random(seed, sn("GOLD"));
    spec.environment.temperature_c = temperature_c;
    let mut device = SimDevice::new(spec);
    device.handle(Request::Configure {
        sample_rate_hz: 1000,
        channel_mask: mask,
    });
    device.handle(Request::StartStream);
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for k in 0..6000 {
        if k == 3000 {
            device.handle(Request::StopStream);
            device.handle(Request::SetInput {
                channel_mask: 0b1010_0101 & mask,
                input: InputSource::Reference,
            });
            device.handle(Request::StartStream);
        }
        let sample = device.next_sample().unwrap();
        for c in sample.codes {
            for b in c.to_le_bytes() {
                hash ^= u64::from(b);
                hash = hash.wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    hash
}

/// Blocks without `[thermal]` give bit-for-bit the samples of the code before the thermal
/// model existed. The fingerprints of the six sensor channels (mask 0x3F) were recorded on
/// commit cb722d5, whose full-mask fingerprints were still those recorded on the code before
/// the thermal model (commit 8d54493: 0x1880_f557_b57a_a332, 0x3ecf_0938_381e_8d76,
/// 0x529e_07fd_5c17_d9e0, 0x1ee5_c15a_60cb_fcbb). The full mask's changed when the temperature
/// channels on their sensor input got their own noise generators (so that streaming them
/// along with the sensors leaves the sensors' samples as they were); re-recorded then.
#[test]
fn blocks_without_thermal_keep_their_samples_bit_for_bit() {
    for (seed, t, sensors, all) in [
        (
            1,
            25.0,
            0xec28_399e_854a_7977_u64,
            0x05d3_6c9c_649d_3d07_u64,
        ),
        (2, 25.0, 0x556b_82ff_9b82_798d, 0xf458_df96_6bdf_5c21),
        (3, 40.0, 0xd292_1230_8b3e_a2e8, 0x4110_decb_dd66_0130),
        (4, -10.0, 0xbb99_86d7_1a24_6621, 0x0e61_b403_e0e4_8de8),
    ] {
        assert_eq!(fingerprint(seed, t, 0x3F), sensors, "seed {seed} at {t} °C");
        assert_eq!(golden_fingerprint(seed, t), all, "seed {seed} at {t} °C");
    }
}

/// The six sensor channels' codes of a stream with mask `mask` (sensor inputs, `n` samples).
fn sensor_codes(spec: BlockSpec, mask: u32, n: usize) -> Vec<[i32; 6]> {
    use crate::mock::SimDevice;
    use crate::protocol::Request;
    let mut device = SimDevice::new(spec);
    device.handle(Request::Configure {
        sample_rate_hz: 1000,
        channel_mask: mask,
    });
    device.handle(Request::StartStream);
    (0..n)
        .map(|_| {
            let codes = device.next_sample().unwrap().codes;
            std::array::from_fn(|k| codes[k])
        })
        .collect()
}

/// Streaming the temperature channels along with the sensors (issue 13: the station records
/// them with every sensor sample) leaves the sensors' codes bit for bit as without them, with
/// and without a thermal model.
#[test]
fn temperature_channels_streamed_along_leave_the_sensor_samples_unchanged() {
    for seed in [1, 5] {
        for spec in [
            BlockSpec::random(seed, sn("GOLD")),
            BlockSpec::random(seed, sn("GOLD")).with_random_thermal(seed),
        ] {
            let thermal = spec.thermal.is_some();
            assert_eq!(
                sensor_codes(spec.clone(), 0x3F, 2000),
                sensor_codes(spec, 0xFF, 2000),
                "seed {seed}, thermal {thermal}"
            );
        }
    }
}
