//! The simulated truth behind a thermal set's window: the true parameters where a window
//! was calibrated. Shared by the thermal tests and `benches/thermal.rs` (which includes
//! this file by path).

use strapcal::storage::SetpointView;
use strapcal_drivers::mock::{BlockSpec, BlockTemperatures};

/// The true parameters where setpoint `sp` of `spec` was calibrated, in the models' orders
/// (accelerometers: S row-major, b; gyros: M, b, G; channels: offset, gain per channel): at
/// the temperatures its sensors' recorded volts truly mean (the ADC path of their channels and
/// their true transfer inverted), the play hysteresis of its leg (a soak: approached
/// heating).
pub fn truth_at(spec: &BlockSpec, sp: &SetpointView, g_unit: f64) -> [Vec<f64>; 3] {
    let (i1, i2) = (channel(spec, "t1"), channel(spec, "t2"));
    let t1 = spec.true_temperature_transfer(i1).unwrap();
    let t2 = spec.true_temperature_transfer(i2).unwrap();
    // Nominal volts are through the ADC path, whose offset and gain depend on the board
    // temperature: a few fixed-point passes.
    let true_c = |v: f64, i: usize, transfer: &strapcal_drivers::mock::TemperatureTransfer| {
        let mut c = t1.temperature_c(v);
        for _ in 0..3 {
            let adc = spec.true_channel_coefficients_at(c);
            c = transfer.temperature_c((v - adc[i].offset_v) / adc[i].gain);
        }
        c
    };
    let core_c = true_c(sp.sensor_v[0], i1, &t1);
    let t2_c = true_c(sp.sensor_v[1], i2, &t2);
    let board_c = true_c(sp.board_v, i1, &t1);
    let h = spec.thermal.as_ref().unwrap().hysteresis_c
        * if sp.leg == strapcal_procedures::thermal::Leg::Cooling {
            -1.0
        } else {
            1.0
        };
    let temps = BlockTemperatures {
        accel_effective_c: core_c - h,
        gyro_effective_c: t2_c - h,
        accel_c: core_c,
        gyro_c: t2_c,
        board_c: core_c,
        ..BlockTemperatures::uniform(0.0, core_c, core_c)
    };
    let truth = spec.sensor_truth_at(g_unit, &temps).unwrap();
    let matrix = |m: nalgebra::Matrix3<f64>| (0..9).map(move |k| m[(k / 3, k % 3)]);
    let accel = matrix(truth.accel_scale_misalignment)
        .chain(truth.accel_bias_mps2.iter().copied())
        .collect();
    let gyro = matrix(truth.gyro_scale_misalignment)
        .chain(truth.gyro_bias_rad_s.iter().copied())
        .chain(matrix(truth.gyro_g_sensitivity_rad_s_per_mps2))
        .collect();
    let channels = spec
        .true_channel_coefficients_at(board_c)
        .iter()
        .flat_map(|c| [c.offset_v, c.gain])
        .collect();
    [accel, gyro, channels]
}

/// The index of channel `name` in `spec`.
pub fn channel(spec: &BlockSpec, name: &str) -> usize {
    spec.channels.iter().position(|c| c.name == name).unwrap()
}
