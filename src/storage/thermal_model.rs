//! The thermal coefficient set as stored and served: the versioned result of procedure
//! `thermal` (docs/thermal.md), in the JSON shared by `strapcal coefficients`,
//! `strapcal compensate`, `strapcal fit thermal` and `GET /api/devices/{serial}/coefficients`.
//!
//! Three models, each a [`ThermalModel`] of `procedures::thermal` (polynomials about T₀ with
//! the full covariance of their coefficients) with the points it was fitted to and the
//! held-out points' compensated residuals:
//!
//! - `accelerometer`: the parameters of `procedures::sensor::accel` (S row-major, b in
//!   m/s²), indexed by the accelerometers' temperature sensor;
//! - `gyro`: those of `procedures::sensor::gyro` (M, b in rad/s, G), indexed by the gyros'
//!   temperature sensor;
//! - `channels`: every calibrated channel's `offset_v` and `gain`, indexed by the board
//!   temperature (the accelerometers' sensor).
//!
//! A temperature index is the sensor's nominal volts through its calibration against the
//! chamber's reference probe (`temperature_sensors`), so it is traceable to the probe.
//!
//! Renaming or removing a field is a breaking change; [`THERMAL_SET_VERSION`] is bumped then.

use serde::{Deserialize, Serialize};
use strapcal_procedures::thermal::{
    HeldOutResidual, Leg, ProbeModel, ThermalEvaluation, ThermalModel, ThermalPoint,
};

/// Version of the thermal set's JSON object.
pub const THERMAL_SET_VERSION: u32 = 1;

/// One model with the data behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThermalGroupView {
    /// What temperature indexes it, e.g. `t1 (accelerometers), calibrated against the probe`.
    pub indexed_by: String,
    /// The fitted model.
    pub model: ThermalModel,
    /// Every point, fitted and held out, in setpoint order (values and full covariance; the
    /// common part shared by all points — the reference standard's — is not in them, see
    /// [`ThermalSetView::reference_u_rel`]).
    pub points: Vec<ThermalPoint>,
    /// The held-out points against the model.
    pub held_out: Vec<HeldOutResidual>,
    /// Ramp only: per point, what was subtracted from the window's own estimate for the
    /// parameters' change through the window (W1, `station::thermal_run::window_drift`), in
    /// the model's parameter order; the window's estimate is the point plus it. Empty for
    /// the soak method and for sets stored before the correction existed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub window_corrections: Vec<Vec<f64>>,
}

/// A temperature sensor's calibration against the chamber's reference probe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TemperatureSensorView {
    /// The channel name, e.g. `t1`.
    pub channel: String,
    /// What it indexes: `accelerometers` or `gyros`.
    pub role: String,
    /// Nominal volts → °C.
    pub calibration: ProbeModel,
}

/// One calibration window of the run: a soaked setpoint, or a window on a ramp leg.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetpointView {
    /// The chamber setpoint (on a ramp: the leg's target), °C.
    pub setpoint_c: f64,
    /// Whether it only verified the model.
    pub held_out: bool,
    /// `soak`, or `heating` / `cooling` on a ramp (sets stored before the ramp method
    /// existed have no field: soak).
    #[serde(default = "soak_leg")]
    pub leg: Leg,
    /// Block time it took to soak, s (0 on a ramp).
    pub soak_s: f64,
    /// The probe's mean reading over the sensor calibration there, °C.
    pub probe_c: f64,
    /// The mean nominal volts of the accelerometers' and the gyros' temperature sensor over
    /// the sensor calibration there (readings before and after it).
    pub sensor_v: [f64; 2],
    /// Their calibrated temperatures, °C: the indexes of the accelerometer and gyro points.
    pub sensor_c: [f64; 2],
    /// Their standard uncertainties (reading scatter, drift over the calibration), °C.
    pub sensor_u_c: [f64; 2],
    /// The accelerometers' sensor over the channel calibration there, nominal volts.
    pub board_v: f64,
    /// Its calibrated temperature, °C: the index of the channel point.
    pub board_c: f64,
    /// Its standard uncertainty, °C.
    pub board_u_c: f64,
}

fn soak_leg() -> Leg {
    Leg::Soak
}

/// A soak of the ramp method: the temperature sensors compared with the probe there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProbeSoakView {
    /// The chamber setpoint, °C.
    pub setpoint_c: f64,
    /// Block time it took, s.
    pub soak_s: f64,
    /// The two temperature sensors' mean nominal volts.
    pub sensor_v: [f64; 2],
    /// The chamber's probe, °C.
    pub probe_c: f64,
    /// Its standard uncertainty, °C.
    pub probe_u_c: f64,
}

/// The thermal set of one run (the JSON stored in `thermal_sets.model`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThermalSetView {
    /// [`THERMAL_SET_VERSION`].
    pub version: u32,
    /// `soak` (setpoints, each soaked) or `ramp` (heating and cooling legs).
    pub method: String,
    /// T₀ of the polynomials, °C.
    pub t0_c: f64,
    /// The range every model is calibrated over (the intersection of theirs), °C.
    pub range_c: [f64; 2],
    /// The calibration windows, in time order (soak: one per setpoint).
    pub setpoints: Vec<SetpointView>,
    /// Ramp: the soaks where the temperature sensors were compared with the probe (empty
    /// for the soak method, whose setpoints are those comparisons).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub probe_soaks: Vec<ProbeSoakView>,
    /// The two temperature sensors.
    pub temperature_sensors: Vec<TemperatureSensorView>,
    /// The accelerometer model.
    pub accelerometer: ThermalGroupView,
    /// The gyro model.
    pub gyro: ThermalGroupView,
    /// The channel model.
    pub channels: ThermalGroupView,
    /// The reference standard's relative standard uncertainty, u(U_ref)/U_ref: an error
    /// common to every setpoint's gains and scale factors, so it is in the models'
    /// constant terms (c_k0), not in the points or the held-out residuals.
    pub reference_u_rel: f64,
}

/// The parameters of all three models at one temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompensationView {
    /// The temperature asked for, °C.
    pub temperature_c: f64,
    /// The accelerometer parameters there.
    pub accelerometer: NamedEvaluation,
    /// The gyro parameters there.
    pub gyro: NamedEvaluation,
    /// The channel coefficients there.
    pub channels: NamedEvaluation,
}

/// An evaluation with the parameters' names and units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NamedEvaluation {
    /// Names, in the model's order.
    pub names: Vec<String>,
    /// Units.
    pub units: Vec<String>,
    /// The evaluation (values, covariance, u, slopes).
    #[serde(flatten)]
    pub evaluation: ThermalEvaluation,
}

impl ThermalSetView {
    /// Every model at `temperature_c`; refused outside a model's calibrated range (the
    /// message names the model, the temperature and the range).
    pub fn compensate(&self, temperature_c: f64) -> Result<CompensationView, String> {
        let eval = |what: &str, group: &ThermalGroupView| {
            let evaluation = group
                .model
                .evaluate(temperature_c)
                .map_err(|e| format!("{what} model: {e}"))?;
            Ok::<_, String>(NamedEvaluation {
                names: group
                    .model
                    .parameters
                    .iter()
                    .map(|p| p.name.clone())
                    .collect(),
                units: group
                    .model
                    .parameters
                    .iter()
                    .map(|p| p.unit.clone())
                    .collect(),
                evaluation,
            })
        };
        Ok(CompensationView {
            temperature_c,
            accelerometer: eval("accelerometer", &self.accelerometer)?,
            gyro: eval("gyro", &self.gyro)?,
            channels: eval("channel", &self.channels)?,
        })
    }

    /// Checks what storage relies on: the version, finite numbers, a non-empty range.
    pub fn check(&self) -> Result<(), String> {
        if self.version != THERMAL_SET_VERSION {
            return Err(format!(
                "version {} (this station writes {THERMAL_SET_VERSION})",
                self.version
            ));
        }
        let [lo, hi] = self.range_c;
        if !(lo.is_finite() && hi.is_finite() && hi > lo) {
            return Err(format!("range_c [{lo}, {hi}] is not a temperature range"));
        }
        for (what, g) in [
            ("accelerometer", &self.accelerometer),
            ("gyro", &self.gyro),
            ("channels", &self.channels),
        ] {
            let m = &g.model;
            let finite = m.covariance.iter().flatten().all(|x| x.is_finite())
                && m.parameters
                    .iter()
                    .flat_map(|p| p.coefficients.iter().chain(&p.u_coefficients))
                    .all(|x| x.is_finite());
            if !finite {
                return Err(format!(
                    "{what} model: a coefficient or covariance is not finite"
                ));
            }
            if m.parameters.is_empty() {
                return Err(format!("{what} model: no parameters"));
            }
        }
        Ok(())
    }
}
