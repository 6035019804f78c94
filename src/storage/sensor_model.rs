//! The accelerometer and gyro coefficient sets as stored and served: the versioned result
//! type of the sensor-level fits (`strapcal_procedures::sensor`), in the JSON shared by
//! `strapcal coefficients`, `strapcal fit` and `GET /api/devices/{serial}/coefficients`.
//!
//! Frames and units as in `procedures::sensor`: block frame, SI units (m/s², rad/s), unit
//! suffixes in the field names; matrices row-major, row i = sensor i. Corrections:
//!
//! ```text
//!     accelerometers  f_meas = S·a + b (+ χᵢ·aᵢ·a⊥(i))     ⇒ a ≈ S⁻¹·(f_meas − b)
//!     gyros           ω_meas = M·ω + b + G·a               ⇒ ω ≈ M⁻¹·(ω_meas − b − G·a)
//! ```
//!
//! Renaming or removing a field is a breaking change; [`SENSOR_SET_VERSION`] is bumped then.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use strapcal_procedures::sensor::segments::{Residual, SegmentUse};
use strapcal_procedures::sensor::{
    AccelEstimate, AccelModel, GSensitivityModel, GyroEstimate, NoiseSource, Parameter,
};

/// Version of the accelerometer / gyro JSON objects.
pub const SENSOR_SET_VERSION: u32 = 1;

/// One fitted parameter, as served.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterView {
    /// Name, e.g. `S_xy`, `b_z`, `G_yy`, `chi_x`.
    pub name: String,
    /// Unit of `value` and `u`.
    pub unit: String,
    /// Estimate.
    pub value: f64,
    /// Standard uncertainty (k = 1).
    pub u: f64,
}

impl From<&Parameter> for ParameterView {
    fn from(p: &Parameter) -> Self {
        Self {
            name: p.name.clone(),
            unit: p.unit.to_owned(),
            value: p.value,
            u: p.u,
        }
    }
}

/// Measured − predicted reading of one segment, per axis, with its standard uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResidualView {
    /// Segment id (the CSV's `segment` column).
    pub segment: u32,
    /// `"fit"` (a fit residual) or `"verify"` (re-measured with the coefficients applied).
    #[serde(rename = "use")]
    pub use_: String,
    /// Residual x, y, z in `unit`.
    pub value: [f64; 3],
    /// Standard uncertainty x, y, z in `unit` (the verification residuals include the
    /// prediction's uncertainty; the fit residuals give the mean's).
    pub u: [f64; 3],
    /// `m/s²` or `rad/s`.
    pub unit: String,
}

impl ResidualView {
    /// A residual from `procedures::sensor::segments`.
    pub fn new(r: &Residual, use_: SegmentUse, unit: &str) -> Self {
        Self {
            segment: r.segment,
            use_: use_.as_str().to_owned(),
            value: vec3(&r.value),
            u: vec3(&r.u),
            unit: unit.to_owned(),
        }
    }
}

/// The accelerometer triad's coefficients (12 parameters, 15 with χ).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AccelerometerEstimateView {
    /// [`SENSOR_SET_VERSION`].
    pub version: u32,
    /// `"linear"` (f = S·a + b) or `"pendulosity"` (with χ).
    pub model: String,
    /// Local gravity the fit used as the reference, m/s².
    pub gravity_mps2: f64,
    /// b, m/s².
    pub bias_mps2: [f64; 3],
    /// u(b), m/s².
    pub bias_u_mps2: [f64; 3],
    /// S (scale factors on the diagonal, misalignment off it), dimensionless, row-major.
    pub scale_misalignment: [[f64; 3]; 3],
    /// u(S), element by element.
    pub scale_misalignment_u: [[f64; 3]; 3],
    /// χ, s²/m, where estimated.
    pub pendulosity_s2_per_m: Option<[f64; 3]>,
    /// u(χ), s²/m, where estimated.
    pub pendulosity_u_s2_per_m: Option<[f64; 3]>,
    /// Every parameter, in covariance order: S_xx … S_zz, b_x … b_z, then chi_x … chi_z.
    pub parameters: Vec<ParameterView>,
    /// Full parameter covariance, same order, in the parameters' units.
    pub covariance: Vec<Vec<f64>>,
    /// Per axis Σ (residual/u)² of the fit.
    pub chi_squared: [f64; 3],
    /// Degrees of freedom per axis.
    pub degrees_of_freedom: usize,
    /// `"given"` (σ² = 1) or `"residuals"` (Birge-scaled).
    pub noise: String,
    /// Per segment residuals (fit and verification).
    pub residuals: Vec<ResidualView>,
}

impl AccelerometerEstimateView {
    /// The view of a fit at gravity `gravity_mps2`, with its residuals.
    pub fn new(est: &AccelEstimate, gravity_mps2: f64, residuals: Vec<ResidualView>) -> Self {
        Self {
            version: SENSOR_SET_VERSION,
            model: if est.pendulosity_s2_per_m.is_some() {
                "pendulosity"
            } else {
                "linear"
            }
            .into(),
            gravity_mps2,
            bias_mps2: vec3(&est.bias_m_per_s2),
            bias_u_mps2: vec3(&est.u_bias_m_per_s2()),
            scale_misalignment: mat3(&est.scale_misalignment),
            scale_misalignment_u: mat3(&est.u_scale_misalignment()),
            pendulosity_s2_per_m: est.pendulosity_s2_per_m.as_ref().map(vec3),
            pendulosity_u_s2_per_m: est.u_pendulosity_s2_per_m().as_ref().map(vec3),
            parameters: est.parameters.iter().map(ParameterView::from).collect(),
            covariance: rows(&est.covariance),
            chi_squared: vec3(&est.chi_squared),
            degrees_of_freedom: est.degrees_of_freedom,
            noise: noise_name(est.noise).into(),
            residuals,
        }
    }

    /// S as a matrix.
    pub fn scale_misalignment_matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.scale_misalignment[i][j])
    }

    /// b as a vector, m/s².
    pub fn bias_vector_mps2(&self) -> Vector3<f64> {
        Vector3::from(self.bias_mps2)
    }
}

/// The gyro triad's coefficients (M, b, G).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GyroEstimateView {
    /// [`SENSOR_SET_VERSION`].
    pub version: u32,
    /// `"full"` (3×3 G) or `"per_axis"` (diagonal G).
    pub g_sensitivity_model: String,
    /// Station latitude the Earth rate was removed for, degrees.
    pub latitude_deg: f64,
    /// Station height, m.
    pub height_m: f64,
    /// b, rad/s.
    pub bias_rad_s: [f64; 3],
    /// u(b), rad/s.
    pub bias_u_rad_s: [f64; 3],
    /// M (scale factors on the diagonal, misalignment off it), dimensionless, row-major.
    pub scale_misalignment: [[f64; 3]; 3],
    /// u(M), element by element.
    pub scale_misalignment_u: [[f64; 3]; 3],
    /// G, (rad/s)/(m/s²), row-major (off-diagonal 0 with the per-axis model).
    pub g_sensitivity_rad_s_per_mps2: [[f64; 3]; 3],
    /// u(G), (rad/s)/(m/s²) (0 where not estimated).
    pub g_sensitivity_u_rad_s_per_mps2: [[f64; 3]; 3],
    /// Every parameter, in covariance order: M_xx … M_zz, b_x … b_z, G.
    pub parameters: Vec<ParameterView>,
    /// Full parameter covariance, same order.
    pub covariance: Vec<Vec<f64>>,
    /// Per axis Σ (residual/u)² of the fit.
    pub chi_squared: [f64; 3],
    /// Degrees of freedom per axis.
    pub degrees_of_freedom: usize,
    /// `"given"` or `"residuals"`.
    pub noise: String,
    /// Per segment residuals (fit and verification).
    pub residuals: Vec<ResidualView>,
}

impl GyroEstimateView {
    /// The view of a fit at `site`, with its residuals.
    pub fn new(
        est: &GyroEstimate,
        site: &strapcal_procedures::sensor::Site,
        residuals: Vec<ResidualView>,
    ) -> Self {
        Self {
            version: SENSOR_SET_VERSION,
            g_sensitivity_model: match est.g_sensitivity_model {
                GSensitivityModel::Full => "full",
                GSensitivityModel::PerAxis => "per_axis",
            }
            .into(),
            latitude_deg: site.latitude_deg,
            height_m: site.height_m,
            bias_rad_s: vec3(&est.bias_rad_per_s),
            bias_u_rad_s: vec3(&est.u_bias_rad_per_s()),
            scale_misalignment: mat3(&est.scale_misalignment),
            scale_misalignment_u: mat3(&est.u_scale_misalignment()),
            g_sensitivity_rad_s_per_mps2: mat3(&est.g_sensitivity_rad_per_s_per_m_per_s2),
            g_sensitivity_u_rad_s_per_mps2: mat3(&est.u_g_sensitivity_rad_per_s_per_m_per_s2()),
            parameters: est.parameters.iter().map(ParameterView::from).collect(),
            covariance: rows(&est.covariance),
            chi_squared: vec3(&est.chi_squared),
            degrees_of_freedom: est.degrees_of_freedom,
            noise: noise_name(est.noise).into(),
            residuals,
        }
    }

    /// M as a matrix.
    pub fn scale_misalignment_matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.scale_misalignment[i][j])
    }

    /// b as a vector, rad/s.
    pub fn bias_vector_rad_s(&self) -> Vector3<f64> {
        Vector3::from(self.bias_rad_s)
    }

    /// G as a matrix, (rad/s)/(m/s²).
    pub fn g_sensitivity_matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.g_sensitivity_rad_s_per_mps2[i][j])
    }
}

/// A stored sensor set: the estimate and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorSetView<T> {
    /// The run that produced it.
    pub run_id: i64,
    /// When that run ended (RFC 3339 UTC).
    pub calibrated_at: String,
    /// The estimate.
    #[serde(flatten)]
    pub estimate: T,
}

/// A sensor estimate about to be stored with a passing run.
#[derive(Debug, Clone, PartialEq)]
pub enum NewSensorSet {
    /// Kind `"accelerometer"`.
    Accelerometer(AccelerometerEstimateView),
    /// Kind `"gyro"`.
    Gyro(GyroEstimateView),
}

impl NewSensorSet {
    /// `"accelerometer"` or `"gyro"`, the stored kind.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Accelerometer(_) => "accelerometer",
            Self::Gyro(_) => "gyro",
        }
    }
}

/// The accelerometer model's name in the JSON.
pub fn accel_model_name(model: &AccelModel) -> &'static str {
    match model {
        AccelModel::Linear => "linear",
        _ => "pendulosity",
    }
}

fn noise_name(noise: NoiseSource) -> &'static str {
    match noise {
        NoiseSource::Given => "given",
        NoiseSource::Residuals => "residuals",
    }
}

fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn mat3(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

fn rows(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}
