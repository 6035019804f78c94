//! The NVM image of `docs/nvm.md`: byte layout, strict decoding, the compensation a board
//! computes with it, and the A/B slots under a power cut at every byte of a write.

use rand::prelude::*;
use strapcal_drivers::ChannelCoefficients;
use strapcal_drivers::nvm::slots::SlotStore;
use strapcal_drivers::nvm::{
    AccelSection, AxisMap, BlockModel, CompensationStatus, Compensator, GyroSection, Metadata,
    Pendulosity, SetKind, SetReference, TemperatureRole, TemperatureTransfer, ThermalGroup,
    ThermalPolynomial, ThermalTarget, crc32c, decode,
};

const ADC_BITS: u8 = 24;
const FULL_SCALE_V: f64 = 10.24;

fn model(seed: u64, thermal: bool) -> BlockModel {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut u = |lo: f64, hi: f64| rng.random_range(lo..hi);
    let channels = (0..8)
        .map(|_| ChannelCoefficients {
            offset_v: u(-1e-3, 1e-3),
            gain: 1.0 + u(-1e-3, 1e-3),
        })
        .collect();
    let near_identity = |u: &mut dyn FnMut(f64, f64) -> f64, e: f64| {
        std::array::from_fn(|i| std::array::from_fn(|j| (i == j) as u8 as f64 + u(-e, e)))
    };
    let accel = AccelSection {
        bias_mps2: [u(-0.1, 0.1), u(-0.1, 0.1), u(-0.1, 0.1)],
        scale_misalignment: near_identity(&mut u, 1e-3),
        pendulosity: Some(Pendulosity {
            chi_s2_per_m: [u(-1e-5, 1e-5), u(-1e-5, 1e-5), u(-1e-5, 1e-5)],
            perpendicular_axis: [2, 2, 0],
        }),
    };
    let gyro = GyroSection {
        bias_rad_s: [u(-2e-4, 2e-4), u(-2e-4, 2e-4), u(-2e-4, 2e-4)],
        scale_misalignment: near_identity(&mut u, 1e-3),
        g_sensitivity_rad_s_per_mps2: std::array::from_fn(|i| {
            std::array::from_fn(|j| if i == j { u(-2e-6, 2e-6) } else { 0.0 })
        }),
    };
    let poly =
        |u: &mut dyn FnMut(f64, f64) -> f64, target: u16, c0: f64, scale: f64| ThermalPolynomial {
            target,
            coefficients: vec![
                c0,
                u(-scale, scale),
                u(-scale, scale) * 1e-2,
                u(-scale, scale) * 1e-4,
            ],
        };
    let thermal_groups = if thermal {
        vec![
            ThermalGroup {
                target: ThermalTarget::Accelerometers,
                index: TemperatureRole::Accelerometers,
                t0_c: 25.0,
                range_c: [-40.0, 60.0],
                margin_c: 1.0,
                polynomials: (0..12)
                    .map(|t| {
                        let c0 = if t < 9 {
                            accel.scale_misalignment[t / 3][t % 3]
                        } else {
                            accel.bias_mps2[t - 9]
                        };
                        poly(&mut u, t as u16, c0, 1e-5)
                    })
                    .collect(),
            },
            ThermalGroup {
                target: ThermalTarget::Channels,
                index: TemperatureRole::Accelerometers,
                t0_c: 25.0,
                range_c: [-40.0, 60.0],
                margin_c: 1.0,
                polynomials: vec![poly(&mut u, 1, 1.0, 1e-6), poly(&mut u, 6, 1e-4, 1e-7)],
            },
        ]
    } else {
        Vec::new()
    };
    BlockModel {
        channels,
        axes: AxisMap {
            channel: [0, 1, 2, 3, 4, 5],
            units_per_v: [
                9.81 / 0.333,
                9.81 / 0.333,
                9.81 / 0.333,
                1f64.to_radians() / 0.5,
                1f64.to_radians() / 0.5,
                1f64.to_radians() / 0.5,
            ],
        },
        accelerometers: Some(accel),
        gyros: Some(gyro),
        thermal: thermal_groups,
        temperature_sensors: vec![
            TemperatureTransfer {
                role: TemperatureRole::Accelerometers,
                channel: 6,
                calibrated: true,
                v0_v: 0.25,
                coefficients: vec![25.0, 100.0, 0.5],
                range_v: [-0.15, 0.6],
            },
            TemperatureTransfer {
                role: TemperatureRole::Gyros,
                channel: 7,
                calibrated: false,
                v0_v: 0.0,
                coefficients: vec![0.0, 100.0],
                range_v: [-FULL_SCALE_V, FULL_SCALE_V],
            },
        ],
        metadata: Metadata {
            serial: format!("SB-{seed:04}"),
            station_id: "station-1".into(),
            software_version: "strapcal 0.1.0".into(),
            calibrated_at: "2026-12-17T06:00:00Z".into(),
            run_id: 42,
            sets: vec![
                SetReference {
                    kind: SetKind::Channels,
                    set_id: 7,
                    run_id: 40,
                    sha256: [0xAB; 32],
                },
                SetReference {
                    kind: SetKind::Gyros,
                    set_id: 9,
                    run_id: 42,
                    sha256: [0x01; 32],
                },
            ],
        },
    }
}

#[test]
fn crc32c_is_castagnoli() {
    assert_eq!(crc32c(b"123456789"), 0xE306_9283);
}

#[test]
fn round_trip_with_and_without_thermal() {
    for seed in 0..20 {
        for thermal in [false, true] {
            let m = model(seed, thermal);
            let image = m.encode().unwrap();
            assert_eq!(&image[..4], b"SCNV");
            assert_eq!(u16::from_le_bytes([image[4], image[5]]), 1);
            assert_eq!(
                u32::from_le_bytes(image[8..12].try_into().unwrap()) as usize,
                image.len() - 16
            );
            assert_eq!(decode(&image).unwrap(), m, "seed {seed} thermal {thermal}");
        }
    }
}

#[test]
fn every_damaged_byte_and_every_truncation_is_refused() {
    let image = model(3, true).encode().unwrap();
    for i in 0..image.len() {
        for flip in [0x01u8, 0x80, 0xFF] {
            let mut bad = image.clone();
            bad[i] ^= flip;
            let e = decode(&bad).expect_err(&format!("byte {i} ^ {flip:#x} accepted"));
            assert!(!e.what.is_empty());
        }
    }
    for len in 0..image.len() {
        assert!(decode(&image[..len]).is_err(), "{len} bytes accepted");
    }
}

/// Damaged sections behind a correct CRC (what a buggy writer produces): refused with the
/// section named, never a panic.
#[test]
fn damaged_sections_with_a_correct_crc_are_refused_by_name() {
    let image = model(5, true).encode().unwrap();
    let mut rng = StdRng::seed_from_u64(99);
    let mut refused = 0;
    for _ in 0..5000 {
        let mut bad = image.clone();
        for _ in 0..rng.random_range(1..4) {
            let i = rng.random_range(16..bad.len());
            bad[i] = rng.random();
        }
        let crc = strapcal_drivers::nvm::crc32c(&[&bad[..12], &bad[16..]].concat());
        bad[12..16].copy_from_slice(&crc.to_le_bytes());
        if let Err(e) = decode(&bad) {
            refused += 1;
            assert!(e.offset <= bad.len(), "{e}");
        }
    }
    assert!(
        refused > 1000,
        "only {refused} of 5000 damaged images refused"
    );
    // A named example: the axes point at a channel the image does not have.
    let mut m = model(5, false);
    m.axes.channel[4] = 9;
    let e = decode(&m.encode().unwrap()).unwrap_err();
    assert!(e.what.contains("axis 4 is on channel 9"), "{e}");
    let mut m = model(5, false);
    m.metadata.sets.push(m.metadata.sets[0].clone());
    let e = decode(&m.encode().unwrap()).unwrap_err();
    assert!(e.what.contains("a second channels set"), "{e}");
}

/// Raw codes made from true inputs through the model's forward equations come back as the
/// inputs: the compensation inverts the model (to the ADC's quantization).
#[test]
fn compensation_inverts_the_model() {
    let half = 2f64.powi(i32::from(ADC_BITS) - 1);
    let volts_per_code = FULL_SCALE_V / half;
    for seed in 0..20 {
        let mut m = model(seed, false);
        m.accelerometers.as_mut().unwrap().pendulosity = None;
        let c = Compensator::new(m.clone(), ADC_BITS, FULL_SCALE_V).unwrap();
        let mut rng = StdRng::seed_from_u64(seed + 1000);
        let a: [f64; 3] = std::array::from_fn(|_| rng.random_range(-9.81..9.81));
        let w: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.1..0.1));
        let acc = m.accelerometers.as_ref().unwrap();
        let gyr = m.gyros.as_ref().unwrap();
        let f: [f64; 3] = std::array::from_fn(|i| {
            (0..3)
                .map(|j| acc.scale_misalignment[i][j] * a[j])
                .sum::<f64>()
                + acc.bias_mps2[i]
        });
        let r: [f64; 3] = std::array::from_fn(|i| {
            (0..3)
                .map(|j| {
                    gyr.scale_misalignment[i][j] * w[j]
                        + gyr.g_sensitivity_rad_s_per_mps2[i][j] * a[j]
                })
                .sum::<f64>()
                + gyr.bias_rad_s[i]
        });
        let mut codes = vec![0i32; 8];
        for k in 0..6 {
            let reading = if k < 3 { f[k] } else { r[k - 3] };
            let ch = usize::from(m.axes.channel[k]);
            let u = reading / m.axes.units_per_v[k];
            let v = u * m.channels[ch].gain + m.channels[ch].offset_v;
            codes[ch] = (v / volts_per_code).round() as i32;
        }
        // Temperature sensor 0 at 0.30 V: 25 + 100·0.05 + 0.5·0.05² °C.
        codes[6] = (0.30 / volts_per_code).round() as i32;
        let out = c.compensate(&codes);
        // One code is 1.2 µV: 36 µm/s² on an accelerometer, 0.04 µrad/s on a gyro.
        for i in 0..3 {
            assert!((out.accel_mps2[i] - a[i]).abs() < 1e-4, "seed {seed} a{i}");
            assert!((out.rate_rad_s[i] - w[i]).abs() < 1e-6, "seed {seed} w{i}");
        }
        let t = 25.0 + 100.0 * (codes[6] as f64 * volts_per_code - 0.25) + 0.5 * 0.05f64.powi(2);
        assert!(
            (out.temperature_c[0] - t).abs() < 1e-3,
            "{:?}",
            out.temperature_c
        );
        assert!(out.status.has(CompensationStatus::NO_THERMAL_MODEL));
        assert!(!out.status.has(CompensationStatus::SATURATED));
    }
}

/// A thermal group replaces its targets by their polynomial at the indexing temperature,
/// clamped (and flagged) beyond the range and margin.
#[test]
fn thermal_groups_replace_their_parameters() {
    let half = 2f64.powi(i32::from(ADC_BITS) - 1);
    let volts_per_code = FULL_SCALE_V / half;
    let m = model(7, true);
    let c = Compensator::new(m.clone(), ADC_BITS, FULL_SCALE_V).unwrap();
    let mut flat = m.clone();
    let mut codes = vec![0i32; 8];
    for (v_t, outside) in [(0.25, false), (0.45, false), (0.9, true)] {
        codes[6] = (v_t / volts_per_code).round() as i32;
        let out = c.compensate(&codes);
        let dv = codes[6] as f64 * volts_per_code - 0.25;
        let t = (25.0 + 100.0 * dv + 0.5 * dv * dv).clamp(-41.0, 61.0);
        // The same frame through a model without thermal groups, the parameters set by hand.
        let eval = |p: &ThermalPolynomial| {
            p.coefficients
                .iter()
                .rev()
                .fold(0.0, |acc, c| acc * (t - 25.0) + c)
        };
        flat.thermal.clear();
        let a = flat.accelerometers.as_mut().unwrap();
        for p in &m.thermal[0].polynomials {
            let k = usize::from(p.target);
            if k < 9 {
                a.scale_misalignment[k / 3][k % 3] = eval(p);
            } else {
                a.bias_mps2[k - 9] = eval(p);
            }
        }
        for p in &m.thermal[1].polynomials {
            let k = usize::from(p.target);
            if k % 2 == 0 {
                flat.channels[k / 2].offset_v = eval(p);
            } else {
                flat.channels[k / 2].gain = eval(p);
            }
        }
        let expected = Compensator::new(flat.clone(), ADC_BITS, FULL_SCALE_V)
            .unwrap()
            .compensate(&codes);
        assert_eq!(out.accel_mps2, expected.accel_mps2, "at {v_t} V");
        assert_eq!(out.rate_rad_s, expected.rate_rad_s, "at {v_t} V");
        assert_eq!(
            out.status.has(CompensationStatus::OUTSIDE_THERMAL_RANGE),
            outside,
            "at {v_t} V ({t} °C)"
        );
    }
}

/// `docs/nvm.md` §6: a power cut after any number of programmed bytes of a write leaves a
/// valid model — the old one until the new commit record's last byte, the new one after.
#[test]
fn a_power_cut_at_every_byte_leaves_the_old_or_the_new_model() {
    let old = model(1, false);
    let new = model(2, true);
    let old_image = old.encode().unwrap();
    let new_image = new.encode().unwrap();
    let crc = |image: &[u8]| u32::from_le_bytes(image[12..16].try_into().unwrap());
    let mut base = SlotStore::new();
    base.write(0, 0, &old_image).unwrap();
    base.activate(0, old_image.len() as u32, crc(&old_image))
        .unwrap();
    assert_eq!(base.boot().unwrap().2, old);
    // The whole write: 20 bytes of record erase, the image, the 20-byte record.
    let total = 20 + new_image.len() as u64 + 20;
    let (mut saw_old, mut saw_new) = (0, 0);
    for cut in 0..=total {
        let mut nvm = base.clone();
        nvm.cut_power_after(cut);
        let written = (|| {
            for (k, chunk) in new_image.chunks(512).enumerate() {
                nvm.write(1, k * 512, chunk).map_err(|_| ())?;
            }
            nvm.activate(1, new_image.len() as u32, crc(&new_image))
                .map_err(|_| ())
        })();
        nvm.restore_power();
        let (slot, _, booted) = nvm.boot().expect("a valid model after every cut");
        if cut < total {
            assert!(
                written.is_err(),
                "cut {cut} of {total} did not stop the write"
            );
            assert_eq!(
                (slot, &booted),
                (0, &old),
                "cut after {cut} of {total} bytes"
            );
            saw_old += 1;
        } else {
            assert!(written.is_ok());
            assert_eq!((slot, &booted), (1, &new), "the full write");
            saw_new += 1;
        }
    }
    assert_eq!((saw_old, saw_new), (total, 1));
}
