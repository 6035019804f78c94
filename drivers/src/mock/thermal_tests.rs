//! Tests of the thermal model: dynamics, hysteresis, outputs against the truth, the seeded
//! draw, TOML and validation.

use nalgebra::Vector3;

use super::*;
use crate::SerialNumber;
use crate::mock::block::{EARTH_RATE_RAD_S, G_MPS2};
use crate::mock::{AirHandle, AirSettings, SimDevice};
use crate::protocol::Request;

fn sn(s: &str) -> SerialNumber {
    SerialNumber::parse(s).unwrap()
}

fn block(seed: u64) -> BlockSpec {
    BlockSpec::random(seed, sn("THERM")).with_random_thermal(seed)
}

fn streaming(device: &mut SimDevice, rate_hz: u32) {
    let all = (1u32 << device.spec().channels.len()) - 1;
    device.handle(Request::Configure {
        sample_rate_hz: rate_hz,
        channel_mask: all,
    });
    device.handle(Request::StartStream);
}

/// Mean of `n` samples per channel, V (codes times lsb), and the temperatures at the middle
/// sample.
fn mean_volts(device: &mut SimDevice, n: usize) -> (Vec<f64>, BlockTemperatures) {
    let adc = &device.spec().adc;
    let lsb_v = adc.full_scale_v / f64::from(1u32 << (adc.bits - 1));
    let mut sum = vec![0.0; device.spec().channels.len()];
    let mut mid = device.temperatures();
    for k in 0..n {
        let s = device.next_sample().unwrap();
        for (acc, c) in sum.iter_mut().zip(&s.codes) {
            *acc += f64::from(*c) * lsb_v;
        }
        if k == n / 2 {
            mid = device.temperatures();
        }
    }
    (sum.iter().map(|v| v / n as f64).collect(), mid)
}

/// What channel i reads at rest (level, Z up, X north) at temperatures `t`, V after the ADC
/// path, from the truth alone: triad models, channel coefficients, temperature transfer.
fn expected_volts(spec: &BlockSpec, t: &BlockTemperatures) -> Vec<f64> {
    let truth = spec.sensor_truth_at(G_MPS2, t).unwrap();
    let coefficients = spec.true_channel_coefficients_at(t.board_c);
    let phi = spec.environment.latitude_deg.to_radians();
    let a = Vector3::new(0.0, 0.0, G_MPS2);
    let w = Vector3::new(
        EARTH_RATE_RAD_S * phi.cos(),
        0.0,
        EARTH_RATE_RAD_S * phi.sin(),
    );
    let f = truth.accel_measured_mps2(&a);
    let g = truth.gyro_measured_rad_s(&w, &a);
    (0..spec.channels.len())
        .map(|i| {
            let v = if let Some(axis) = truth.accel_channels.iter().position(|&c| c == i) {
                f[axis] / G_MPS2 * truth.accel_v_per_g[axis]
            } else if let Some(axis) = truth.gyro_channels.iter().position(|&c| c == i) {
                g[axis].to_degrees() * truth.gyro_v_per_deg_s[axis]
            } else {
                let at = if spec.channels[i].name == "t2" {
                    t.t2_c
                } else {
                    t.t1_c
                };
                spec.true_temperature_transfer(i).unwrap().voltage_v(at)
            };
            coefficients[i].gain * v + coefficients[i].offset_v
        })
        .collect()
}

fn thermal_mut(spec: &mut BlockSpec) -> &mut ThermalSpec {
    spec.thermal.as_mut().unwrap()
}

#[test]
fn at_constant_air_the_block_converges_to_air_plus_self_heating_with_tau() {
    for (seed, initial, air_c) in [(1, None, 40.0), (2, Some(25.0), 40.0), (3, None, -20.0)] {
        let mut spec = block(seed);
        let th = thermal_mut(&mut spec);
        th.tau_s = 100.0;
        th.t2_tau_s = 10.0;
        th.self_heating_c = 2.0;
        th.initial_c = initial;
        let air = AirHandle::new(AirSettings {
            initial_c: air_c,
            ..AirSettings::default()
        });
        let mut device = SimDevice::new(spec);
        device.attach_air(&air);
        let probe = device.thermal_probe();
        let start = initial.unwrap_or(air_c);
        assert_eq!(probe.latest().block_c, start);
        streaming(&mut device, 100);
        for _ in 0..10_000 {
            device.next_sample().unwrap();
        }
        let t = probe.latest();
        assert!((t.time_s - 100.0).abs() < 1e-6, "{t:?}");
        assert!((air.snapshot().time_s - 100.0).abs() < 1e-6);
        let want = start + (air_c + 2.0 - start) * (1.0 - (-1.0f64).exp());
        assert!(
            (t.block_c - want).abs() < 1e-6,
            "seed {seed}: {t:?}, want {want}"
        );
        assert_eq!(t.air_c, air_c);
        for _ in 0..90_000 {
            device.next_sample().unwrap();
        }
        let t = probe.latest();
        // 10 τ: within e^-10 of the end value.
        assert!((t.block_c - (air_c + 2.0)).abs() < 1e-3 * (air_c + 2.0 - start).abs());
        assert!((t.t2_c - t.block_c).abs() < 1e-3, "{t:?}");
    }
}

#[test]
fn without_air_the_block_follows_the_environment_temperature() {
    let mut spec = block(4);
    spec.environment.temperature_c = 30.0;
    let th = thermal_mut(&mut spec);
    th.tau_s = 50.0;
    th.self_heating_c = 0.0;
    th.initial_c = Some(20.0);
    let mut device = SimDevice::new(spec);
    streaming(&mut device, 100);
    for _ in 0..5_000 {
        device.next_sample().unwrap();
    }
    let t = device.temperatures();
    let want = 30.0 - 10.0 * (-1.0f64).exp();
    assert!((t.block_c - want).abs() < 1e-6, "{t:?}");
    assert_eq!(t.air_c, 30.0);
}

/// An air ramp at `rate_c_per_min` from 20 °C to `to_c` and the block following it.
fn ramping_device(spec: BlockSpec, rate_c_per_min: f64, to_c: f64) -> (SimDevice, AirHandle) {
    let air = AirHandle::new(AirSettings {
        initial_c: 20.0,
        tau_s: 10.0,
        damping: 1.0,
        max_ramp_c_per_min: 10.0,
        ..AirSettings::default()
    });
    air.command(to_c, Some(rate_c_per_min));
    let mut device = SimDevice::new(spec);
    device.attach_air(&air);
    (device, air)
}

#[test]
fn a_ramp_makes_t1_lead_t2_by_rate_times_tau2_also_through_the_adc() {
    for seed in [5, 6, 7] {
        let mut spec = block(seed);
        let th = thermal_mut(&mut spec);
        th.tau_s = 60.0;
        th.t2_tau_s = 120.0;
        th.self_heating_c = 0.0;
        let rate_c_per_min = 1.0;
        let (mut device, _air) = ramping_device(spec.clone(), rate_c_per_min, 80.0);
        streaming(&mut device, 100);
        // 1500 s: ≫ the lags (10, 60, 120 s); the air is still ramping (until 3600 s).
        for _ in 0..150_000 {
            device.next_sample().unwrap();
        }
        let t = device.temperatures();
        let want = rate_c_per_min / 60.0 * 120.0;
        assert!((t.t1_c - t.t2_c - want).abs() < 1e-3, "{t:?}");
        // The core lags the air by r·τ = 1 °C.
        assert!((t.air_c - t.block_c - 1.0).abs() < 1e-3, "{t:?}");
        // Through the ADC: channel coefficients at the board temperature, the sensors'
        // true transfers; 1 s of samples centred on the temperatures compared.
        let (volts, mid) = mean_volts(&mut device, 101);
        let coefficients = spec.true_channel_coefficients_at(mid.board_c);
        let reading = |i: usize| {
            let v = (volts[i] - coefficients[i].offset_v) / coefficients[i].gain;
            spec.true_temperature_transfer(i).unwrap().temperature_c(v)
        };
        let (t1, t2) = (reading(6), reading(7));
        assert!(
            (t1 - mid.t1_c).abs() < 0.005,
            "seed {seed}: t1 {t1} vs {mid:?}"
        );
        assert!(
            (t1 - t2 - want).abs() < 0.01,
            "seed {seed}: t1 − t2 = {}",
            t1 - t2
        );
    }
}

#[test]
fn heating_and_cooling_through_the_same_temperature_differ_by_the_hysteresis() {
    let h = 0.5;
    let mut spec = BlockSpec::random(8, sn("HYST")).with_datasheet_max_thermal();
    let th = thermal_mut(&mut spec);
    th.tau_s = 10.0;
    th.t2_tau_s = 10.0;
    th.self_heating_c = 0.0;
    th.hysteresis_c = h;
    let (mut device, air) = ramping_device(spec.clone(), 2.0, 40.0);
    streaming(&mut device, 10);
    let crossing = |device: &mut SimDevice, up: bool| loop {
        device.next_sample().unwrap();
        let t = device.temperatures();
        if (up && t.accel_c >= 30.0) || (!up && t.accel_c <= 30.0) {
            return t;
        }
    };
    let heating = crossing(&mut device, true);
    for _ in 0..(600 * 10) {
        device.next_sample().unwrap();
    }
    air.command(20.0, Some(2.0));
    let cooling = crossing(&mut device, false);
    // The play operator: h below while heating, h above while cooling.
    for (t, sign) in [(heating, -1.0), (cooling, 1.0)] {
        assert!(
            (t.accel_effective_c - (t.accel_c + sign * h)).abs() < 1e-9,
            "{t:?}"
        );
        assert!(
            (t.gyro_effective_c - (t.gyro_c + sign * h)).abs() < 1e-9,
            "{t:?}"
        );
        assert!((t.accel_c - 30.0).abs() < 0.01);
    }
    // The parameters: the accelerometer bias differs by the slope over 2h.
    let up = spec.sensor_truth_at(G_MPS2, &heating).unwrap();
    let down = spec.sensor_truth_at(G_MPS2, &cooling).unwrap();
    let l = THERMAL_LIMITS;
    let bias_g = |eff: f64| {
        let d = eff - 25.0;
        l.accel_bias_g_per_c * d + l.accel_bias_g_per_c2 * d * d
    };
    for i in 0..3 {
        let diff = (down.accel_bias_mps2[i] - up.accel_bias_mps2[i]) / G_MPS2;
        let want = bias_g(cooling.accel_effective_c) - bias_g(heating.accel_effective_c);
        assert!((diff - want).abs() < 1e-12, "{diff} vs {want}");
        // ≈ 2h·slope at 30 °C.
        assert!(
            (diff - 2.0 * h * (l.accel_bias_g_per_c + 2.0 * l.accel_bias_g_per_c2 * 5.0)).abs()
                < 2e-6
        );
        assert!(down.gyro_bias_rad_s[i] > up.gyro_bias_rad_s[i]);
    }
}

#[test]
fn averaged_outputs_match_the_truth_at_the_temperatures() {
    let max = BlockSpec::random(9, sn("MAX")).with_datasheet_max_thermal();
    for spec in [block(10), block(11), block(12), max] {
        for (air_c, initial_c) in [(55.0, 55.0), (-15.0, -15.0), (45.0, 25.0)] {
            let mut spec = spec.clone();
            spec.environment.temperature_c = air_c;
            let th = thermal_mut(&mut spec);
            th.self_heating_c = 0.0;
            th.initial_c = Some(initial_c);
            let mut device = SimDevice::new(spec.clone());
            streaming(&mut device, 1000);
            let (volts, mid) = mean_volts(&mut device, 4001);
            let want = expected_volts(&spec, &mid);
            let at_t0 = expected_volts(&spec, &BlockTemperatures::uniform(0.0, 25.0, 25.0));
            for (i, ch) in spec.channels.iter().enumerate() {
                // 4001 samples of ≤ 30 µV noise: σ ≤ 0.5 µV; a warming block (45 in 25)
                // moves ≤ 0.07 °C over the 4 s, symmetric about the middle sample.
                assert!(
                    (volts[i] - want[i]).abs() < 3e-6,
                    "{} {}: {} V vs {} V at {mid:?}",
                    spec.serial,
                    ch.name,
                    volts[i],
                    want[i]
                );
                if initial_c != 25.0 && spec.serial.as_str() == "MAX" {
                    // The thermal effect is far above the tolerance.
                    assert!((want[i] - at_t0[i]).abs() > 50e-6, "{}", ch.name);
                }
            }
        }
    }
}

#[test]
fn the_parameters_follow_the_documented_polynomials() {
    let spec = block(13);
    let t = BlockTemperatures {
        accel_effective_c: 47.0,
        gyro_effective_c: -3.0,
        board_c: 51.0,
        ..BlockTemperatures::uniform(0.0, 50.0, 50.0)
    };
    let base = spec.sensor_truth(G_MPS2).unwrap();
    let hot = spec.sensor_truth_at(G_MPS2, &t).unwrap();
    let deg_h = std::f64::consts::PI / 180.0 / 3600.0;
    for i in 0..3 {
        let k = spec.channels[i].thermal;
        let d = 47.0 - 25.0;
        let want =
            base.accel_bias_mps2[i] + (k.bias_g_per_c * d + k.bias_g_per_c2 * d * d) * G_MPS2;
        assert!((hot.accel_bias_mps2[i] - want).abs() < 1e-15);
        let want = base.accel_scale_misalignment[(i, i)]
            + (k.scale_ppm_per_c * d + k.scale_ppm_per_c2 * d * d) * 1e-6;
        assert!((hot.accel_scale_misalignment[(i, i)] - want).abs() < 1e-13);
        for j in (0..3).filter(|&j| j != i) {
            let want = base.accel_scale_misalignment[(i, j)] + k.cross_axis_per_c[j] * d;
            assert!((hot.accel_scale_misalignment[(i, j)] - want).abs() < 1e-15);
        }
        let k = spec.channels[3 + i].thermal;
        let d = -3.0 - 25.0;
        let want = base.gyro_bias_rad_s[i]
            + (k.bias_deg_h_per_c * d + k.bias_deg_h_per_c2 * d * d) * deg_h;
        assert!((hot.gyro_bias_rad_s[i] - want).abs() < 1e-18);
        let want = base.gyro_scale_misalignment[(i, i)]
            + (k.scale_ppm_per_c * d + k.scale_ppm_per_c2 * d * d) * 1e-6;
        assert!((hot.gyro_scale_misalignment[(i, i)] - want).abs() < 1e-13);
        assert_eq!(
            hot.gyro_g_sensitivity_rad_s_per_mps2,
            base.gyro_g_sensitivity_rad_s_per_mps2
        );
    }
    for (c, ch) in spec
        .true_channel_coefficients_at(51.0)
        .iter()
        .zip(&spec.channels)
    {
        assert!(
            (c.offset_v - ch.adc_offset_v - ch.thermal.adc_offset_v_per_c * 26.0).abs() < 1e-15
        );
        assert!(
            (c.gain - 1.0 - ch.adc_gain_error - ch.thermal.adc_gain_per_c * 26.0).abs() < 1e-15
        );
    }
    // At T0 everything is the block without thermal model.
    let at_t0 = BlockTemperatures::uniform(0.0, 25.0, 25.0);
    assert_eq!(
        spec.sensor_truth_at(G_MPS2, &at_t0),
        spec.sensor_truth(G_MPS2)
    );
    assert_eq!(
        spec.true_channel_coefficients_at(25.0),
        spec.true_channel_coefficients()
    );
    // The transfer inverts.
    let tr = spec.true_temperature_transfer(6).unwrap();
    for t in [-40.0, 0.0, 25.0, 60.0, 100.0] {
        assert!((tr.temperature_c(tr.voltage_v(t)) - t).abs() < 1e-9);
    }
    assert!(spec.true_temperature_transfer(0).is_none());
}

#[test]
fn seeded_draws_stay_within_the_limits_and_the_max_variant_sits_on_them() {
    let l = THERMAL_LIMITS;
    let within = |v: f64, limit: f64| v.abs() <= limit;
    for seed in 0..300 {
        let plain = BlockSpec::random(seed, sn("R"));
        let spec = plain.clone().with_random_thermal(seed);
        spec.validate().unwrap();
        assert_eq!(spec, plain.clone().with_random_thermal(seed));
        assert_eq!(spec.thermal, Some(ThermalSpec::default()));
        for (ch, before) in spec.channels.iter().zip(&plain.channels) {
            let k = ch.thermal;
            assert!(within(k.adc_offset_v_per_c, l.adc_offset_v_per_c));
            assert!(within(k.adc_gain_per_c, l.adc_gain_per_c));
            assert_eq!(ch.adc_offset_v, before.adc_offset_v);
            match (&ch.sensor, &before.sensor) {
                (SensorSpec::Accelerometer { axis, .. }, b) => {
                    assert_eq!(&ch.sensor, b);
                    assert!(within(k.bias_g_per_c, l.accel_bias_g_per_c));
                    assert!(within(k.bias_g_per_c2, l.accel_bias_g_per_c2));
                    assert!(within(k.scale_ppm_per_c, l.accel_scale_ppm_per_c));
                    assert!(within(k.scale_ppm_per_c2, l.accel_scale_ppm_per_c2));
                    assert!(
                        k.cross_axis_per_c
                            .iter()
                            .all(|c| within(*c, l.accel_cross_axis_per_c))
                    );
                    assert_eq!(k.cross_axis_per_c[axis.index()], 0.0);
                    assert_eq!(k.bias_deg_h_per_c, 0.0);
                }
                (SensorSpec::Gyro { axis, .. }, b) => {
                    assert_eq!(&ch.sensor, b);
                    assert!(within(k.bias_deg_h_per_c, l.gyro_bias_deg_h_per_c));
                    assert!(within(k.bias_deg_h_per_c2, l.gyro_bias_deg_h_per_c2));
                    assert!(within(k.scale_ppm_per_c, l.gyro_scale_ppm_per_c));
                    assert!(within(k.scale_ppm_per_c2, l.gyro_scale_ppm_per_c2));
                    assert!(
                        k.cross_axis_per_c
                            .iter()
                            .all(|c| within(*c, l.gyro_cross_axis_per_c))
                    );
                    assert_eq!(k.cross_axis_per_c[axis.index()], 0.0);
                    assert_eq!(k.bias_g_per_c, 0.0);
                }
                (
                    SensorSpec::Temperature { v_per_c, offset_v },
                    SensorSpec::Temperature {
                        v_per_c: v0,
                        offset_v: o0,
                    },
                ) => {
                    assert!(within(
                        v_per_c / v0 - 1.0,
                        l.temperature_v_per_c_rel + 1e-12
                    ));
                    assert!(within(offset_v - o0, l.temperature_offset_v));
                    assert!(within(
                        k.quadratic_v_per_c2,
                        l.temperature_quadratic_v_per_c2
                    ));
                }
                other => panic!("{other:?}"),
            }
        }
    }
    // The datasheet values themselves.
    assert_eq!(l.accel_bias_g_per_c, 0.1e-3);
    assert!(l.accel_scale_ppm_per_c <= 100.0);
    let max = BlockSpec::random(1, sn("M")).with_datasheet_max_thermal();
    max.validate().unwrap();
    let k = max.channels[0].thermal;
    assert_eq!(k.bias_g_per_c, l.accel_bias_g_per_c);
    assert_eq!(k.bias_g_per_c2, l.accel_bias_g_per_c2);
    assert_eq!(k.scale_ppm_per_c, l.accel_scale_ppm_per_c);
    assert_eq!(
        k.cross_axis_per_c,
        [0.0, l.accel_cross_axis_per_c, l.accel_cross_axis_per_c]
    );
    let k = max.channels[5].thermal;
    assert_eq!(k.bias_deg_h_per_c, l.gyro_bias_deg_h_per_c);
    assert_eq!(k.scale_ppm_per_c2, l.gyro_scale_ppm_per_c2);
    assert_eq!(k.adc_gain_per_c, l.adc_gain_per_c);
    let k = max.channels[7].thermal;
    assert_eq!(k.quadratic_v_per_c2, l.temperature_quadratic_v_per_c2);
    assert_eq!(k.adc_offset_v_per_c, l.adc_offset_v_per_c);
}

#[test]
fn thermal_sections_round_trip_through_toml() {
    let mut spec = block(14);
    thermal_mut(&mut spec).initial_c = Some(-5.0);
    let text = spec.to_toml();
    assert!(
        text.contains("[thermal]") && text.contains("bias_g_per_c"),
        "{text}"
    );
    assert_eq!(BlockSpec::from_toml(&text).unwrap(), spec);
    // Without thermal nothing about it is written.
    let plain = BlockSpec::random(14, sn("THERM"));
    assert!(!plain.to_toml().contains("thermal"));

    let example =
        BlockSpec::from_toml(include_str!("../../../examples/block-thermal.toml")).unwrap();
    assert!(example.thermal.is_some());
    assert!(example.channels.iter().all(|c| !c.thermal.is_zero()));
    assert_eq!(BlockSpec::from_toml(&example.to_toml()).unwrap(), example);
}

#[test]
fn bad_thermal_keys_are_refused_naming_the_block_and_the_key() {
    let base = include_str!("../../../examples/block-thermal.toml");
    assert!(BlockSpec::from_toml(base).is_ok());
    let cases = [
        ("tau_s = 1800.0", "tau_s = 0.0", "thermal.tau_s"),
        ("tau_s = 1800.0", "tau_s = -5.0", "thermal.tau_s"),
        ("t2_tau_s = 300.0", "t2_tau_s = nan", "thermal.t2_tau_s"),
        (
            "hysteresis_c = 0.05",
            "hysteresis_c = -1.0",
            "thermal.hysteresis_c",
        ),
        (
            "self_heating_c = 1.5",
            "self_heating_c = inf",
            "thermal.self_heating_c",
        ),
        (
            "bias_g_per_c = 8e-5",
            "bias_g_per_c = 0.5",
            "channel ax: thermal.bias_g_per_c",
        ),
        (
            "bias_deg_h_per_c = 0.21",
            "bias_deg_h_per_c = 0.21, bias_g_per_c = 1e-5",
            "channel gx: thermal.bias_g_per_c does not apply",
        ),
        (
            "cross_axis_per_c = [0.0, 1e-6, -5e-7]",
            "cross_axis_per_c = [1e-6, 1e-6, -5e-7]",
            "channel ax: thermal.cross_axis_per_c entry of its own axis",
        ),
        ("t0_c = 25.0", "t0_c = 25.0\nfoo = 1", "unknown field `foo`"),
    ];
    for (from, to, want) in cases {
        assert!(base.contains(from), "{from}");
        let err = BlockSpec::from_toml(&base.replacen(from, to, 1)).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains(want), "{to}: {msg}");
        if !want.starts_with("unknown") {
            assert!(msg.contains("block SB-THERMAL-01"), "{msg}");
        }
    }
    // Channel coefficients without a [thermal] section.
    let mut spec = BlockSpec::random(1, sn("NOSECTION"));
    spec.channels[2].thermal.bias_g_per_c = 1e-5;
    let err = spec.validate().unwrap_err().to_string();
    assert!(
        err.contains("block NOSECTION") && err.contains("channel az"),
        "{err}"
    );
}

#[test]
fn an_attached_air_does_not_change_a_block_without_thermal_and_the_probe_sees_it() {
    let spec = BlockSpec::random(15, sn("AIR"));
    let air = AirHandle::new(AirSettings {
        initial_c: 10.0,
        ..AirSettings::default()
    });
    air.command(30.0, None);
    let mut plain = SimDevice::new(spec.clone());
    let mut with_air = SimDevice::new(spec);
    with_air.attach_air(&air);
    let probe = with_air.thermal_probe();
    streaming(&mut plain, 100);
    streaming(&mut with_air, 100);
    // The probe from another thread, as behind a SimBoard or a firmware task.
    let worker = std::thread::spawn(move || {
        for _ in 0..6_000 {
            assert_eq!(plain.next_sample(), with_air.next_sample());
        }
    });
    worker.join().unwrap();
    let t = probe.latest();
    assert!((t.time_s - 60.0).abs() < 1e-6, "{t:?}");
    assert_eq!(t.air_c, air.snapshot().air_c);
    assert!(t.air_c > 10.5, "{t:?}");
    assert_eq!(t.block_c, 25.0);
}

/// Samples per second generated, without and with the thermal model (an 8-hour thermal
/// procedure at 100 Hz is ≈ 2.9·10⁶ samples of 8 channels). Prints the figures; no timed
/// assertion. `cargo test -p strapcal-drivers --release --lib speed -- --ignored --nocapture`
#[test]
#[ignore = "a measurement, run with --ignored --nocapture"]
fn speed_with_and_without_thermal() {
    let n = 1_000_000;
    for (what, spec, rate_hz) in [
        ("no thermal", BlockSpec::random(16, sn("SPEED")), 100),
        ("thermal", block(16), 100),
        ("no thermal", BlockSpec::random(16, sn("SPEED")), 1000),
        ("thermal", block(16), 1000),
    ] {
        let air = AirHandle::new(AirSettings::default());
        air.command(60.0, Some(1.0));
        let mut device = SimDevice::new(spec);
        device.attach_air(&air);
        streaming(&mut device, rate_hz);
        let start = std::time::Instant::now();
        let mut sum = 0i64;
        for _ in 0..n {
            sum += i64::from(device.next_sample().unwrap().codes[0]);
        }
        let s = start.elapsed().as_secs_f64();
        println!(
            "{what}: {n} samples (8 channels, {rate_hz} Hz, air attached) in {s:.3} s: \
             {:.0} samples/s ({sum})",
            n as f64 / s
        );
    }
}
