//! The simulated rig (and the simulated positioner) moving the simulated block: its
//! accelerometer and gyro channels read what the motion model says, Earth rate included.

use strapcal_drivers::Board;
use strapcal_drivers::mock::block::{EARTH_RATE_RAD_S, G_MPS2, SensorSpec};
use strapcal_drivers::mock::{
    self, BlockSpec, MotionHandle, MotionSite, MotionState, Pacing, PtyBoardServer,
    PtyPositionerServer, SimBoard, SimDevice, SimPositioner,
};
use strapcal_drivers::rig::{BlockAxis, Orientation, RateCommand, Rig, SimRig, open_serial_rig};
use strapcal_drivers::transport::{SerialSettings, open_serial};

use crate::{quick_link, quick_rig, spec};

/// Per-channel mean of the sensor inputs in volts, skipping the settling samples.
async fn mean_volts(board: &mut dyn Board) -> Vec<f64> {
    mean_volts_over(board, 4000).await
}

/// Channel means over `n` samples at 1 kHz after 200 discarded.
async fn mean_volts_over(board: &mut dyn Board, n: usize) -> Vec<f64> {
    let v = volts(board, 200 + n).await;
    let kept = &v[200..];
    (0..kept[0].len())
        .map(|i| kept.iter().map(|s| s[i]).sum::<f64>() / kept.len() as f64)
        .collect()
}

/// What channel `i` of `spec` reads (after its ADC path) for a sensor output of `v_sensor`.
fn through_adc(spec: &BlockSpec, i: usize, v_sensor: f64) -> f64 {
    let ch = &spec.channels[i];
    (1.0 + ch.adc_gain_error) * v_sensor + ch.adc_offset_v
}

/// Accelerometer `i` for a specific force of `f_g` g along its axis and `cross_g` (g, block
/// X, Y, Z) for its cross-axis sensitivity (the own-axis entry does not matter).
fn accel_v(spec: &BlockSpec, i: usize, f_g: f64, cross_g: [f64; 3]) -> f64 {
    let SensorSpec::Accelerometer {
        bias_g,
        scale_error_ppm,
        v_per_g,
        cross_axis,
        ..
    } = spec.channels[i].sensor
    else {
        panic!("channel {i} is an accelerometer")
    };
    let cross: f64 = (0..3).map(|j| cross_axis[j] * cross_g[j]).sum();
    through_adc(
        spec,
        i,
        v_per_g * ((1.0 + scale_error_ppm * 1e-6) * f_g + cross + bias_g),
    )
}

/// Gyro `i` for a rate of `w_deg_s` about its axis, `f_g` g along it and the rate `cross_deg_s`
/// (°/s, block X, Y, Z) for its cross-axis sensitivity (the own-axis entry does not matter).
fn gyro_v(spec: &BlockSpec, i: usize, w_deg_s: f64, f_g: f64, cross_deg_s: [f64; 3]) -> f64 {
    let SensorSpec::Gyro {
        bias_deg_h,
        g_sensitivity_deg_h_per_g,
        scale_error_ppm,
        v_per_deg_s,
        cross_axis,
        ..
    } = spec.channels[i].sensor
    else {
        panic!("channel {i} is a gyro")
    };
    let cross: f64 = (0..3).map(|j| cross_axis[j] * cross_deg_s[j]).sum();
    let drift_deg_s = (bias_deg_h + g_sensitivity_deg_h_per_g * f_g) / 3600.0;
    through_adc(
        spec,
        i,
        v_per_deg_s * (w_deg_s * (1.0 + scale_error_ppm * 1e-6) + cross + drift_deg_s),
    )
}

/// What the block feels in `state`: specific force in g and rate in °/s, block X, Y, Z (the
/// inputs of the cross-axis terms, which are far too small to hide a wrong main term).
fn felt(state: &MotionState) -> ([f64; 3], [f64; 3]) {
    let f = state.specific_force_block_mps2 / G_MPS2;
    let w = state.angular_rate_block_rad_s;
    (
        [f.x, f.y, f.z],
        [w.x.to_degrees(), w.y.to_degrees(), w.z.to_degrees()],
    )
}

fn felt_resting(o: &Orientation, site: &MotionSite) -> ([f64; 3], [f64; 3]) {
    felt(&MotionState::resting(&o.c_block_from_ned(), site))
}

fn felt_rotating(o: &Orientation, rate: &RateCommand, site: &MotionSite) -> ([f64; 3], [f64; 3]) {
    felt(&MotionState::rotating_mean(
        &o.c_block_from_ned(),
        &rate.rate_vector_block_rad_s(),
        site,
    ))
}

/// 5 µV: well above the noise of a 4000-sample mean (≤ 0.5 µV) and quantization.
const TOL_V: f64 = 5e-6;

fn assert_close(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() < TOL_V,
        "{what}: read {got:.7} V, expected {want:.7} V"
    );
}

#[tokio::test]
async fn simulated_rig_turns_the_block_and_the_channels_follow() {
    let spec = spec(11);
    let mut device = SimDevice::new(spec.clone());
    let mut rig = SimRig::for_device(&mut device);
    let site = rig.site();
    let mut board = SimBoard::new(device);
    let u_deg_s = EARTH_RATE_RAD_S.to_degrees();
    let (sin, cos) = 55f64.to_radians().sin_cos();

    // At rest (no command yet): Z up, X north; Earth rate U·cos φ on X, U·sin φ on Z.
    let (f, w) = felt_resting(&Orientation::z_up_x_north(), &site);
    let v = mean_volts(&mut board).await;
    assert_close("az at rest", v[2], accel_v(&spec, 2, 1.0, f));
    assert_close("gx at rest", v[3], gyro_v(&spec, 3, u_deg_s * cos, 0.0, w));
    assert_close("gz at rest", v[5], gyro_v(&spec, 5, u_deg_s * sin, 1.0, w));

    // +X up: ax reads +1 g, az only its bias (and its cross-axis sensitivity to X).
    let x_up = Orientation::face_up(BlockAxis::X, true);
    rig.position(&x_up).await.unwrap();
    let (f, w) = felt_resting(&x_up, &site);
    let v = mean_volts(&mut board).await;
    assert_close("ax, +X up", v[0], accel_v(&spec, 0, 1.0, f));
    assert_close("ay, +X up", v[1], accel_v(&spec, 1, 0.0, f));
    assert_close("az, +X up", v[2], accel_v(&spec, 2, 0.0, f));
    // X is vertical now: it senses the vertical Earth rate and the g-sensitive drift.
    assert_close("gx, +X up", v[3], gyro_v(&spec, 3, u_deg_s * sin, 1.0, w));

    // −Y up.
    let y_down = Orientation::face_up(BlockAxis::Y, false);
    rig.position(&y_down).await.unwrap();
    let (f, _) = felt_resting(&y_down, &site);
    let v = mean_volts(&mut board).await;
    assert_close("ay, −Y up", v[1], accel_v(&spec, 1, -1.0, f));

    // Back to Z up, then 10 °/s about Z: gz gains 10 °/s on top of the vertical Earth rate;
    // the horizontal Earth rate averages out over whole revolutions, so gx reads its drift
    // (and, through its cross-axis sensitivity, part of the Z rate).
    let z_up = Orientation::z_up_x_north();
    rig.position(&z_up).await.unwrap();
    let still = mean_volts(&mut board).await;
    let turn = RateCommand::new(BlockAxis::Z, 10f64.to_radians()).unwrap();
    rig.rotate(&turn).await.unwrap();
    let (f, w) = felt_rotating(&z_up, &turn, &site);
    // One whole revolution: 36 s at 10 °/s.
    let v = mean_volts_over(&mut board, 36_000).await;
    assert_close(
        "gz at +10 °/s",
        v[5],
        gyro_v(&spec, 5, 10.0 + u_deg_s * sin, 1.0, w),
    );
    assert_close("gx while turning", v[3], gyro_v(&spec, 3, 0.0, 0.0, w));
    assert_close("az while turning", v[2], accel_v(&spec, 2, 1.0, f));
    let none = [0.0; 3];
    let step_v = gyro_v(&spec, 5, 10.0, 0.0, none) - gyro_v(&spec, 5, 0.0, 0.0, none);
    assert_close("gz step", v[5] - still[5], step_v);
    // The Earth-rate term is far above the tolerance: a model without it would fail here.
    assert!(
        gyro_v(&spec, 5, u_deg_s * sin, 0.0, none) - gyro_v(&spec, 5, 0.0, 0.0, none)
            > 100.0 * TOL_V
    );
    rig.stop().await.unwrap();
    let v = mean_volts(&mut board).await;
    assert_close("gz stopped", v[5], still[5]);
}

#[tokio::test]
async fn an_attached_rig_at_rest_changes_nothing() {
    let spec = spec(12);
    let mut moved = SimDevice::new(spec.clone());
    let mut rig = SimRig::for_device(&mut moved);
    rig.position(&Orientation::z_up_x_north()).await.unwrap();
    let mut with_rig = SimBoard::new(moved);
    let mut without = SimBoard::new(SimDevice::new(spec));
    for board in [&mut with_rig as &mut dyn Board, &mut without] {
        board.configure(1000, 0xFF).await.unwrap();
        board.start_stream().await.unwrap();
    }
    let (mut a, mut b) = (Vec::new(), Vec::new());
    with_rig.read_samples(&mut a, 500).await.unwrap();
    without.read_samples(&mut b, 500).await.unwrap();
    assert_eq!(a, b);
}

#[tokio::test]
async fn simulated_rig_moves_the_block_behind_the_protocol_path() {
    let spec = spec(13);
    let mut device = SimDevice::new(spec.clone());
    let mut rig = SimRig::for_device(&mut device);
    let mut board = mock::in_process(device, quick_link());
    let x_down = Orientation::face_up(BlockAxis::X, false);
    rig.position(&x_down).await.unwrap();
    let (f, _) = felt_resting(&x_down, &rig.site());
    let v = mean_volts(&mut board).await;
    assert_close("ax, −X up", v[0], accel_v(&spec, 0, -1.0, f));
    assert!(rig.describe().starts_with("sim"));
}

#[tokio::test]
async fn block_and_positioner_each_on_a_pty() {
    let spec = spec(14);
    let mut device = SimDevice::new(spec.clone());
    let site = MotionSite::from_environment(&spec.environment);
    let handle = MotionHandle::new(MotionState::at_rest(&spec.environment));
    device.attach_motion(&handle);
    let board_server = PtyBoardServer::start(device, Pacing::Simulated).unwrap();
    let rig_server = PtyPositionerServer::start(SimPositioner::new().drive(handle, site)).unwrap();
    let mut board = open_serial(
        board_server.path(),
        &SerialSettings::default(),
        quick_link(),
    )
    .unwrap();
    let mut rig = open_serial_rig(rig_server.path(), &quick_rig())
        .await
        .unwrap();

    let y_up = Orientation::face_up(BlockAxis::Y, true);
    rig.position(&y_up).await.unwrap();
    let (f, _) = felt_resting(&y_up, &site);
    let v = mean_volts(&mut board).await;
    assert_close("ay, +Y up", v[1], accel_v(&spec, 1, 1.0, f));
    assert_close("az, +Y up", v[2], accel_v(&spec, 2, 0.0, f));
    let (sin, _) = 55f64.to_radians().sin_cos();
    let turn = RateCommand::new(BlockAxis::Y, -20f64.to_radians()).unwrap();
    rig.rotate(&turn).await.unwrap();
    let (_, w) = felt_rotating(&y_up, &turn, &site);
    // One whole revolution: 18 s at 20 °/s.
    let v = mean_volts_over(&mut board, 18_000).await;
    let u_deg_s = EARTH_RATE_RAD_S.to_degrees();
    assert_close(
        "gy at −20 °/s",
        v[4],
        gyro_v(&spec, 4, -20.0 + u_deg_s * sin, 1.0, w),
    );
}

/// Reads `n` samples of the board's channels in volts (stream started and stopped here).
async fn volts(board: &mut dyn Board, n: usize) -> Vec<Vec<f64>> {
    let identity = board.identify().await.unwrap();
    board
        .configure(1000, identity.all_channels_mask())
        .await
        .unwrap();
    board.start_stream().await.unwrap();
    let mut samples = Vec::new();
    while samples.len() < n {
        let room = n - samples.len();
        board.read_samples(&mut samples, room).await.unwrap();
    }
    board.stop_stream().await.unwrap();
    samples
        .iter()
        .map(|s| {
            s.codes
                .iter()
                .map(|&c| f64::from(c) * identity.volts_per_code())
                .collect()
        })
        .collect()
}

#[tokio::test]
async fn the_table_really_turns_the_horizontal_earth_rate_through_the_gyros() {
    // 45 °/s about Z up: one turn in 8 s. Averaged over eighths of the turn, gx and gy trace
    // the horizontal Earth rate U·cos φ turning in the block frame, shrunk by the averaging
    // over 45° (sin(π/8)/(π/8)); the mean model of earlier versions shows none of it.
    for (latitude, mean_table) in [(0.0, false), (48.0, false), (70.0, false), (48.0, true)] {
        let mut spec = spec(21);
        spec.environment.latitude_deg = latitude;
        let mut device = SimDevice::new(spec.clone());
        let rig = SimRig::for_device(&mut device);
        let mut rig = if mean_table {
            rig.with_mean_table()
        } else {
            rig
        };
        let mut board = SimBoard::new(device);
        rig.position(&Orientation::z_up_x_north()).await.unwrap();
        let turn = RateCommand::new(BlockAxis::Z, 45f64.to_radians()).unwrap();
        rig.rotate(&turn).await.unwrap();
        let v = volts(&mut board, 8000).await;
        let chunk_mean = |k: usize, ch: usize| {
            v[k * 1000..(k + 1) * 1000]
                .iter()
                .map(|s| s[ch])
                .sum::<f64>()
                / 1000.0
        };
        let whole = |ch: usize| (0..8).map(|k| chunk_mean(k, ch)).sum::<f64>() / 8.0;
        let per_deg_h = |ch: usize| {
            gyro_v(&spec, ch, 1.0 / 3600.0, 0.0, [0.0; 3]) - gyro_v(&spec, ch, 0.0, 0.0, [0.0; 3])
        };
        let expected_deg_h = EARTH_RATE_RAD_S.to_degrees()
            * 3600.0
            * latitude.to_radians().cos()
            * if mean_table {
                0.0
            } else {
                (std::f64::consts::PI / 8.0).sin() / (std::f64::consts::PI / 8.0)
            };
        for k in 0..8 {
            let x = (chunk_mean(k, 3) - whole(3)) / per_deg_h(3);
            let y = (chunk_mean(k, 4) - whole(4)) / per_deg_h(4);
            // 0.2 °/h: the noise and drift of the random block over 1 s chunks reach
            // ≈ 0.1 °/h; the turning signal is 6.2 … 14.7 °/h.
            assert!(
                (x.hypot(y) - expected_deg_h).abs() < 0.2,
                "latitude {latitude}, mean table {mean_table}, eighth {k}: {:.3} °/h, \
                 expected {expected_deg_h:.3} °/h",
                x.hypot(y)
            );
        }
    }
}

#[tokio::test]
async fn a_rate_set_without_waiting_shows_the_ramp_and_the_wait_skips_it() {
    let spec = spec(22);
    let mut device = SimDevice::new(spec.clone());
    let mut rig = SimRig::for_device(&mut device);
    let mut board = SimBoard::new(device);
    rig.position(&Orientation::z_up_x_north()).await.unwrap();
    let turn = RateCommand::new(BlockAxis::Z, 20f64.to_radians()).unwrap();
    // Without the wait: 100 °/s² takes 0.2 s to reach 20 °/s.
    rig.set_rate(&turn).await.unwrap();
    let v = volts(&mut board, 400).await;
    let none = [0.0; 3];
    let per_deg_s = gyro_v(&spec, 5, 1.0, 0.0, none) - gyro_v(&spec, 5, 0.0, 0.0, none);
    let rate_at = |k: usize| (v[k][5] - v[0][5]) / per_deg_s;
    assert!((rate_at(100) - 10.0).abs() < 0.3, "{}", rate_at(100));
    assert!((rate_at(300) - 20.0).abs() < 0.3, "{}", rate_at(300));
    // With it: steady from the first sample.
    rig.position(&Orientation::z_up_x_north()).await.unwrap();
    let still = volts(&mut board, 50).await;
    rig.rotate(&turn).await.unwrap();
    let v = volts(&mut board, 300).await;
    // The input settling (τ = 2 ms) takes a few samples from the static reading.
    assert!(((v[20][5] - still[49][5]) / per_deg_s - 20.0).abs() < 0.3);
    assert!(((v[299][5] - v[20][5]) / per_deg_s).abs() < 0.05);
    let readout = rig.handle().table_readout().unwrap();
    assert!(readout.steady);
    assert!((readout.rate_rad_s - turn.rate_rad_s).abs() < 1e-12);
    // Stopping ramps down; the wait skips that as well and the block rests.
    rig.stop().await.unwrap();
    rig.wait_settled().await.unwrap();
    let v = volts(&mut board, 100).await;
    assert!(
        ((v[99][5] - still[49][5]) / per_deg_s).abs() < 0.05,
        "{} °/s after the stop",
        (v[99][5] - still[49][5]) / per_deg_s
    );
}
