//! How the simulated block moves: its orientation and table rate, turned into what its
//! sensors feel (specific force and angular rate in the block frame).
//!
//! Without a rig the simulated block rests level, Z up, X north (Y west) at
//! [`Environment::latitude_deg`]; a rig ([`crate::rig::SimRig`], or the simulated positioner
//! [`super::positioner`]) changes that through a [`MotionHandle`] shared with the block's
//! [`super::SimDevice`].
//!
//! Frames (as in `procedures::sensor`): NED (north, east, down) and the block frame;
//! orientations are C_b←n (`c_block_from_ned`). At rest C_b←n = diag(1, −1, −1).
//!
//! ```text
//!     f_b = −g·C_b←n·(0, 0, 1)                 specific force, m/s² (points up)
//!     Ω_b = C_b←n·(U·cos φ, 0, −U·sin φ)       Earth rate, rad/s, U = 7.292115e-5 rad/s
//!     ω_b = Ω_b                                static
//! ```
//!
//! On a rate table the block really turns ([`super::table`]): a state with
//! [`MotionState::table`] set is integrated by the device sample by sample (attitude, Earth
//! rate and gravity projected into the moving block frame, ramps, wobble, ripple), so the
//! horizontal Earth rate is a sinusoid across the table axis that averages out over whole
//! revolutions only. The old model, the **mean over whole revolutions** (no rotation within a
//! revolution), stays as the explicit option [`MotionState::rotating_mean`]
//! ([`crate::rig::SimRig::with_mean_table`]), never the default:
//!
//! ```text
//!     f_b = (f_b·e)·e        ω_b = ω_t + (Ω_b·e)·e
//! ```
//!
//! which is what `procedures::sensor::gyro` fits for rate segments of whole revolutions
//! (table axis vertical: ω = ω_table + U·sin φ·up).
//!
//! Sensor outputs (before the ADC path), with "g" = [`G_MPS2`] the accelerometers' unit:
//!
//! ```text
//!     accelerometer i: v = v_per_g·(((1 + k_i)·f_i + Σ_j≠i c_ij·f_j)/G + bias_g)
//!     gyro i:          v = v_per_deg_s·(ω_i[°/s]·(1 + k_i) + Σ_j≠i c_ij·ω_j[°/s]
//!                                       + (bias_deg_h + G_i·f_i/G)/3600)
//! ```
//!
//! with k_i = `scale_error_ppm`·10⁻⁶, c_ij = the sensor's `cross_axis[j]` (misalignment; 0 on
//! its own axis) and G_i = `g_sensitivity_deg_h_per_g` (own axis only). What a station
//! should estimate from these outputs: [`super::truth::SensorTruth`].
//!
//! Vibration ([`MotionState::vibration_rms_mps2`], [`MotionState::vibration_rms_rad_s`]) is
//! not part of these means: the analog front end ([`super::analog`]) adds it per sample as
//! white Gaussian noise of that rms on every accelerometer (per axis, v_per_g·vib/G) and gyro
//! (v_per_deg_s·vib[°/s]) input.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use nalgebra::{Rotation3, Vector3};

use super::block::{Axis, BlockSpec, EARTH_RATE_RAD_S, Environment, G_MPS2, SensorSpec};
use super::table::{TableImperfections, TableMotion, TableReadout};

/// Where the simulated block is on the Earth, for gravity and the Earth rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionSite {
    /// Geodetic latitude, degrees north.
    pub latitude_deg: f64,
    /// Local gravity magnitude, m/s² (default [`G_MPS2`] = 9.81, the method notes' value).
    pub local_g_mps2: f64,
}

impl MotionSite {
    /// The block description's latitude with g = [`G_MPS2`].
    pub fn from_environment(environment: &Environment) -> Self {
        Self {
            latitude_deg: environment.latitude_deg,
            local_g_mps2: G_MPS2,
        }
    }

    /// The Earth-rate vector in NED, rad/s: (U·cos φ, 0, −U·sin φ).
    pub fn earth_rate_ned_rad_s(&self) -> Vector3<f64> {
        let phi = self.latitude_deg.to_radians();
        Vector3::new(
            EARTH_RATE_RAD_S * phi.cos(),
            0.0,
            -EARTH_RATE_RAD_S * phi.sin(),
        )
    }
}

/// C_b←n of the block at rest: level, Z up, X north, Y west.
pub fn rest_c_block_from_ned() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_diagonal(&Vector3::new(
        1.0, -1.0, -1.0,
    )))
}

/// What the block's sensors feel: specific force and angular rate, both in the block frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState {
    /// Specific force (non-gravitational acceleration; +g up at rest), block frame, m/s².
    pub specific_force_block_mps2: Vector3<f64>,
    /// Angular rate relative to inertial space (Earth rate included), block frame, rad/s.
    pub angular_rate_block_rad_s: Vector3<f64>,
    /// Vibration of the specific force, m/s² rms, per axis: white, zero-mean, independent
    /// from sample to sample and channel to channel, added on each accelerometer's input by
    /// the analog front end (not part of [`sensor_voltage_v`]). 0 = none (every constructor).
    pub vibration_rms_mps2: f64,
    /// Vibration of the angular rate, rad/s rms, per axis: like
    /// [`MotionState::vibration_rms_mps2`], on each gyro's input. 0 = none (every constructor).
    pub vibration_rms_rad_s: f64,
    /// The table turning: the device integrates this motion from the sample it picks the
    /// state up ([`super::table::TurningTable`]), and the two fields above are only the
    /// state at its start. `None`: the state holds as it is.
    pub table: Option<TableMotion>,
}

impl MotionState {
    /// The block at rest level, Z up, X north at `environment`'s latitude, g = [`G_MPS2`]:
    /// f = (0, 0, g), ω = (U·cos φ, 0, U·sin φ). This is the state of a block without a rig.
    pub fn at_rest(environment: &Environment) -> Self {
        let phi = environment.latitude_deg.to_radians();
        Self {
            specific_force_block_mps2: Vector3::new(0.0, 0.0, G_MPS2),
            angular_rate_block_rad_s: Vector3::new(
                EARTH_RATE_RAD_S * phi.cos(),
                0.0,
                EARTH_RATE_RAD_S * phi.sin(),
            ),
            vibration_rms_mps2: 0.0,
            vibration_rms_rad_s: 0.0,
            table: None,
        }
    }

    /// A static block in orientation `c_block_from_ned` (C_b←n) at `site`.
    pub fn resting(c_block_from_ned: &Rotation3<f64>, site: &MotionSite) -> Self {
        Self {
            specific_force_block_mps2: -site.local_g_mps2 * (c_block_from_ned * Vector3::z()),
            angular_rate_block_rad_s: c_block_from_ned * site.earth_rate_ned_rad_s(),
            vibration_rms_mps2: 0.0,
            vibration_rms_rad_s: 0.0,
            table: None,
        }
    }

    /// A block on a rate table turning steadily at `table_rate_block_rad_s` (block frame,
    /// relative to the Earth) from orientation `c_block_from_ned`, with `imperfections`; the
    /// device integrates the rotation ([`super::table`]). A zero or non-finite rate gives
    /// [`MotionState::resting`].
    pub fn turning(
        c_block_from_ned: &Rotation3<f64>,
        table_rate_block_rad_s: &Vector3<f64>,
        site: &MotionSite,
        imperfections: TableImperfections,
    ) -> Self {
        let norm = table_rate_block_rad_s.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Self::resting(c_block_from_ned, site);
        }
        Self::on_table(TableMotion {
            c_start: *c_block_from_ned,
            axis_block: nalgebra::Unit::new_normalize(*table_rate_block_rad_s),
            rate_rad_s: norm,
            start_rate_rad_s: norm,
            start_angle_rad: 0.0,
            site: *site,
            imperfections,
        })
    }

    /// The state of a table in `motion` (at its start; the device integrates from there).
    pub fn on_table(motion: TableMotion) -> Self {
        let resting = Self::resting(&motion.c_start, &motion.site);
        let mut state = super::table::TurningTable::new(motion, resting).state();
        state.table = Some(motion);
        state
    }

    /// This state's vibration with the specific force and rate of `still`, not turning.
    pub fn with_static(self, still: MotionState) -> Self {
        Self {
            specific_force_block_mps2: still.specific_force_block_mps2,
            angular_rate_block_rad_s: still.angular_rate_block_rad_s,
            table: None,
            ..self
        }
    }

    /// The **mean** over whole revolutions of a block on a rate table (module docs): an
    /// explicit option that does not resolve the rotation. Orientation `c_block_from_ned` at
    /// the start, turning at `table_rate_block_rad_s` (block frame, relative to the Earth).
    /// A zero or non-finite rate gives [`MotionState::resting`].
    pub fn rotating_mean(
        c_block_from_ned: &Rotation3<f64>,
        table_rate_block_rad_s: &Vector3<f64>,
        site: &MotionSite,
    ) -> Self {
        let rest = Self::resting(c_block_from_ned, site);
        let norm = table_rate_block_rad_s.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return rest;
        }
        let e = table_rate_block_rad_s / norm;
        Self {
            specific_force_block_mps2: e * rest.specific_force_block_mps2.dot(&e),
            angular_rate_block_rad_s: table_rate_block_rad_s
                + e * rest.angular_rate_block_rad_s.dot(&e),
            vibration_rms_mps2: 0.0,
            vibration_rms_rad_s: 0.0,
            table: None,
        }
    }

    /// The same state with vibration of `rms_mps2` (specific force) and `rms_rad_s` (rate)
    /// per axis (see the fields).
    pub fn with_vibration(mut self, rms_mps2: f64, rms_rad_s: f64) -> Self {
        self.vibration_rms_mps2 = rms_mps2;
        self.vibration_rms_rad_s = rms_rad_s;
        self
    }
}

fn component(v: &Vector3<f64>, axis: Axis) -> f64 {
    v[axis.index()]
}

/// Σ_j c_j·v_j (the cross-axis term; the own-axis entry of `cross_axis` is 0).
fn cross_term(cross_axis: &[f64; 3], v: &Vector3<f64>) -> f64 {
    cross_axis[0] * v.x + cross_axis[1] * v.y + cross_axis[2] * v.z
}

/// The output voltage of `spec`'s sensor on `channel` in motion state `state`, before the
/// ADC path (equations in the module docs); `None` if there is no such channel. Vibration
/// is not included (it is noise the analog front end adds per sample).
pub fn sensor_voltage_v(spec: &BlockSpec, channel: usize, state: &MotionState) -> Option<f64> {
    let sensor = &spec.channels.get(channel)?.sensor;
    Some(sensor_output_v(
        sensor,
        spec.environment.temperature_c,
        state,
    ))
}

/// The output voltage of `sensor` in motion state `state` (a temperature sensor at
/// `temperature_c`, linear), before the ADC path (equations in the module docs).
pub fn sensor_output_v(sensor: &SensorSpec, temperature_c: f64, state: &MotionState) -> f64 {
    let f = &state.specific_force_block_mps2;
    let w = &state.angular_rate_block_rad_s;
    match sensor {
        SensorSpec::Accelerometer {
            axis,
            bias_g,
            scale_error_ppm,
            v_per_g,
            cross_axis,
        } => {
            // Written so that a zero cross_axis adds exactly 0: bit-for-bit the model
            // before the cross-axis terms existed.
            let f_g = (1.0 + scale_error_ppm * 1e-6) * (component(f, *axis) / G_MPS2)
                + cross_term(cross_axis, f) / G_MPS2;
            v_per_g * (f_g + bias_g)
        }
        SensorSpec::Gyro {
            axis,
            bias_deg_h,
            g_sensitivity_deg_h_per_g,
            scale_error_ppm,
            v_per_deg_s,
            cross_axis,
        } => {
            // A zero cross_axis adds exactly 0 (bit-for-bit the model before it existed).
            let rate_deg_s = component(w, *axis).to_degrees() * (1.0 + scale_error_ppm * 1e-6)
                + cross_term(cross_axis, w).to_degrees();
            let f_g = component(f, *axis) / G_MPS2;
            let drift_deg_s = (bias_deg_h + g_sensitivity_deg_h_per_g * f_g) / 3600.0;
            v_per_deg_s * (rate_deg_s + drift_deg_s)
        }
        SensorSpec::Temperature { v_per_c, offset_v } => offset_v + v_per_c * temperature_c,
    }
}

/// The rms, V, that vibration in `state` adds to the input of `spec`'s sensor on `channel`:
/// v_per_g·vib_mps2/G for an accelerometer, v_per_deg_s·vib_rad_s[°/s] for a gyro, 0 for
/// other sensors or a missing channel.
pub fn vibration_rms_v(spec: &BlockSpec, channel: usize, state: &MotionState) -> f64 {
    match spec.channels.get(channel).map(|c| &c.sensor) {
        Some(SensorSpec::Accelerometer { v_per_g, .. }) => {
            v_per_g * state.vibration_rms_mps2 / G_MPS2
        }
        Some(SensorSpec::Gyro { v_per_deg_s, .. }) => {
            v_per_deg_s * state.vibration_rms_rad_s.to_degrees()
        }
        _ => 0.0,
    }
}

#[derive(Debug)]
struct Shared {
    state: Mutex<MotionState>,
    // Bumped after every write, so a reader polling once per sample only locks on a change.
    version: AtomicU64,
    // The turning table's readout at the latest sample, with the version of the state it
    // integrates.
    readout: Mutex<Option<(u64, TableReadout)>>,
}

/// A motion state shared between a rig (writer) and simulated devices (readers).
///
/// Cloning gives another handle to the same state. A device attached with
/// [`super::SimDevice::attach_motion`] picks up a new state before its next sample.
#[derive(Debug, Clone)]
pub struct MotionHandle {
    shared: Arc<Shared>,
}

impl MotionHandle {
    /// A handle holding `initial`.
    pub fn new(initial: MotionState) -> Self {
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(initial),
                version: AtomicU64::new(1),
                readout: Mutex::new(None),
            }),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, MotionState> {
        // A writer cannot leave the state half-written (it is one assignment), so a poisoned
        // lock still holds a consistent state.
        self.shared.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Replaces the state.
    pub fn set(&self, state: MotionState) {
        let mut guard = self.lock();
        *guard = state;
        self.shared.version.fetch_add(1, Ordering::Release);
    }

    /// The current state.
    pub fn get(&self) -> MotionState {
        *self.lock()
    }

    /// The table's angle and rate at the device's latest sample, if a device integrates the
    /// current state (`None` before its first sample after [`MotionHandle::set`], or when
    /// the table is not turning).
    pub fn table_readout(&self) -> Option<TableReadout> {
        let version = self.shared.version.load(Ordering::Acquire);
        let guard = self
            .shared
            .readout
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        match *guard {
            Some((v, readout)) if v == version => Some(readout),
            _ => None,
        }
    }

    /// A reader that reports each new state once.
    pub fn receiver(&self) -> MotionReceiver {
        MotionReceiver {
            handle: self.clone(),
            seen: 0,
        }
    }
}

/// The device side of a [`MotionHandle`]: [`MotionReceiver::poll`] returns a state only
/// when it changed since the last poll (the first poll always returns one).
#[derive(Debug)]
pub struct MotionReceiver {
    handle: MotionHandle,
    seen: u64,
}

impl MotionReceiver {
    /// The state, if it changed since the last call.
    pub fn poll(&mut self) -> Option<MotionState> {
        if self.handle.shared.version.load(Ordering::Acquire) == self.seen {
            return None;
        }
        // Read the version under the lock: it matches the state returned.
        let state = self.handle.lock();
        self.seen = self.handle.shared.version.load(Ordering::Acquire);
        Some(*state)
    }

    /// Reports the table's readout for the state last returned by [`MotionReceiver::poll`].
    pub fn report_table(&self, readout: TableReadout) {
        let mut guard = self
            .handle
            .shared
            .readout
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        *guard = Some((self.seen, readout));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SerialNumber;

    #[test]
    fn rest_orientation_gives_the_legacy_state_bit_for_bit() {
        let env = Environment::default();
        let site = MotionSite::from_environment(&env);
        let a = MotionState::resting(&rest_c_block_from_ned(), &site);
        let b = MotionState::at_rest(&env);
        for i in 0..3 {
            assert_eq!(
                a.specific_force_block_mps2[i],
                b.specific_force_block_mps2[i]
            );
            assert_eq!(a.angular_rate_block_rad_s[i], b.angular_rate_block_rad_s[i]);
        }
        let spec = BlockSpec::random(4, SerialNumber::parse("M").unwrap());
        for ch in 0..spec.channels.len() {
            assert_eq!(
                sensor_voltage_v(&spec, ch, &a),
                Some(spec.sensor_voltage_v(ch))
            );
        }
        assert_eq!(sensor_voltage_v(&spec, 99, &a), None);
    }

    #[test]
    fn the_mean_table_about_the_vertical_keeps_only_the_vertical_earth_rate() {
        let site = MotionSite::from_environment(&Environment::default());
        let c = rest_c_block_from_ned();
        let rate = Vector3::new(0.0, 0.0, 0.2);
        let s = MotionState::rotating_mean(&c, &rate, &site);
        let up = EARTH_RATE_RAD_S * 55f64.to_radians().sin();
        assert!((s.angular_rate_block_rad_s - Vector3::new(0.0, 0.0, 0.2 + up)).norm() < 1e-18);
        assert!((s.specific_force_block_mps2 - Vector3::new(0.0, 0.0, G_MPS2)).norm() < 1e-12);
        let still = MotionState::rotating_mean(&c, &Vector3::zeros(), &site);
        assert_eq!(still, MotionState::resting(&c, &site));
    }

    #[test]
    fn receiver_reports_each_change_once() {
        let handle = MotionHandle::new(MotionState::at_rest(&Environment::default()));
        let mut rx = handle.receiver();
        assert!(rx.poll().is_some());
        assert!(rx.poll().is_none());
        handle.set(MotionState::resting(
            &Rotation3::identity(),
            &MotionSite::from_environment(&Environment::default()),
        ));
        assert!(rx.poll().is_some());
        assert!(rx.poll().is_none());
    }
}
