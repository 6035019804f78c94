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
    /// Standard uncertainty x, y, z in `unit`: √(u_mean² + J·C·Jᵀ), the segment mean's and
    /// the prediction's (`procedures::sensor::segments`). Right for a verification residual;
    /// for a fit residual it is an upper bound (a fitted point's residual is smaller, by its
    /// leverage), so fit residuals are for looking at, not for judging. The channel set's
    /// uncertainty is not in it: it is common to reading and prediction.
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
    /// The channel coefficient set the fit was made against (the device's current channel
    /// set when the set was stored; in a `full` run the run's own); `None` if the device had
    /// no channel set then.
    #[serde(default)]
    pub channel_set_id: Option<i64>,
    /// The run that produced that channel set.
    #[serde(default)]
    pub channel_run_id: Option<i64>,
    /// Whether the device's current channel set is no longer `channel_set_id` (the set was
    /// fitted on readings corrected by another channel set than the block now holds): the
    /// set should be recalibrated.
    #[serde(default)]
    pub stale: bool,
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

impl NewSensorSet {
    /// The estimate's parameter list, in covariance order.
    pub fn parameters(&self) -> &[ParameterView] {
        match self {
            Self::Accelerometer(view) => &view.parameters,
            Self::Gyro(view) => &view.parameters,
        }
    }

    /// Checks that the estimate can be stored and read back: every number finite, the
    /// covariance square with one row per parameter, the parameter count the model's, the
    /// version known. The error names the offending field.
    pub(crate) fn check(&self) -> Result<(), String> {
        let mut numbers = Numbers::default();
        let (version, parameters, covariance, residuals, expected) = match self {
            Self::Accelerometer(v) => {
                numbers.scalar("gravity_mps2", v.gravity_mps2);
                numbers.vector("bias_mps2", &v.bias_mps2);
                numbers.vector("bias_u_mps2", &v.bias_u_mps2);
                numbers.matrix("scale_misalignment", &v.scale_misalignment);
                numbers.matrix("scale_misalignment_u", &v.scale_misalignment_u);
                if let Some(chi) = &v.pendulosity_s2_per_m {
                    numbers.vector("pendulosity_s2_per_m", chi);
                }
                if let Some(chi) = &v.pendulosity_u_s2_per_m {
                    numbers.vector("pendulosity_u_s2_per_m", chi);
                }
                numbers.vector("chi_squared", &v.chi_squared);
                let expected = match v.model.as_str() {
                    "linear" => 12,
                    "pendulosity" => 15,
                    other => {
                        return Err(format!("model {other:?} is not linear or pendulosity"));
                    }
                };
                if (expected == 15) != v.pendulosity_s2_per_m.is_some() {
                    return Err(format!(
                        "pendulosity_s2_per_m does not match model {:?}",
                        v.model
                    ));
                }
                (
                    v.version,
                    &v.parameters,
                    &v.covariance,
                    &v.residuals,
                    expected,
                )
            }
            Self::Gyro(v) => {
                numbers.scalar("latitude_deg", v.latitude_deg);
                numbers.scalar("height_m", v.height_m);
                numbers.vector("bias_rad_s", &v.bias_rad_s);
                numbers.vector("bias_u_rad_s", &v.bias_u_rad_s);
                numbers.matrix("scale_misalignment", &v.scale_misalignment);
                numbers.matrix("scale_misalignment_u", &v.scale_misalignment_u);
                numbers.matrix(
                    "g_sensitivity_rad_s_per_mps2",
                    &v.g_sensitivity_rad_s_per_mps2,
                );
                numbers.matrix(
                    "g_sensitivity_u_rad_s_per_mps2",
                    &v.g_sensitivity_u_rad_s_per_mps2,
                );
                numbers.vector("chi_squared", &v.chi_squared);
                let expected = match v.g_sensitivity_model.as_str() {
                    "full" => 21,
                    "per_axis" => 15,
                    other => {
                        return Err(format!(
                            "g_sensitivity_model {other:?} is not full or per_axis"
                        ));
                    }
                };
                (
                    v.version,
                    &v.parameters,
                    &v.covariance,
                    &v.residuals,
                    expected,
                )
            }
        };
        let noise = match self {
            Self::Accelerometer(v) => &v.noise,
            Self::Gyro(v) => &v.noise,
        };
        if !matches!(noise.as_str(), "given" | "residuals") {
            return Err(format!("noise {noise:?} is not given or residuals"));
        }
        if version != SENSOR_SET_VERSION {
            return Err(format!(
                "version {version} is not the supported {SENSOR_SET_VERSION}"
            ));
        }
        for (i, p) in parameters.iter().enumerate() {
            numbers.scalar_at("parameters", i, "value", p.value);
            numbers.scalar_at("parameters", i, "u", p.u);
        }
        for (i, row) in covariance.iter().enumerate() {
            if let Some(j) = row.iter().position(|x| !x.is_finite()) {
                numbers.scalar(&format!("covariance[{i}][{j}]"), row[j]);
            }
        }
        for (i, r) in residuals.iter().enumerate() {
            for (field, v) in [("value", &r.value), ("u", &r.u)] {
                if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                    numbers.scalar(&format!("residuals[{i}].{field}[{k}]"), v[k]);
                }
            }
        }
        if let Some(field) = numbers.first_bad {
            return Err(format!("{field} is not finite"));
        }
        if parameters.len() != expected {
            return Err(format!(
                "parameters has {} entries, the model has {expected}",
                parameters.len()
            ));
        }
        let mut names: Vec<&str> = parameters.iter().map(|p| p.name.as_str()).collect();
        names.sort_unstable();
        if let Some(pair) = names.windows(2).find(|pair| pair[0] == pair[1]) {
            return Err(format!("parameters: name {:?} appears twice", pair[0]));
        }
        if let Some(p) = parameters.iter().find(|p| p.name.is_empty()) {
            return Err(format!("parameters: an empty name (unit {:?})", p.unit));
        }
        if covariance.len() != parameters.len() {
            return Err(format!(
                "covariance has {} rows, expected {} (one per parameter)",
                covariance.len(),
                parameters.len()
            ));
        }
        if let Some((i, row)) = covariance
            .iter()
            .enumerate()
            .find(|(_, row)| row.len() != parameters.len())
        {
            return Err(format!(
                "covariance row {i} has {} entries, expected {} (square)",
                row.len(),
                parameters.len()
            ));
        }
        if let Some(r) = residuals
            .iter()
            .find(|r| SegmentUse::parse(&r.use_).is_none())
        {
            return Err(format!(
                "residuals: segment {} has use {:?}, not fit or verify",
                r.segment, r.use_
            ));
        }
        Ok(())
    }
}

/// Remembers the first non-finite number met, by field name.
#[derive(Default)]
struct Numbers {
    first_bad: Option<String>,
}

impl Numbers {
    fn scalar(&mut self, field: &str, x: f64) {
        if self.first_bad.is_none() && !x.is_finite() {
            self.first_bad = Some(field.to_owned());
        }
    }

    fn scalar_at(&mut self, list: &str, index: usize, field: &str, x: f64) {
        if self.first_bad.is_none() && !x.is_finite() {
            self.first_bad = Some(format!("{list}[{index}].{field}"));
        }
    }

    fn vector(&mut self, field: &str, v: &[f64; 3]) {
        for (i, x) in v.iter().enumerate() {
            self.scalar_at_index(field, i, *x);
        }
    }

    fn matrix(&mut self, field: &str, m: &[[f64; 3]; 3]) {
        for (i, row) in m.iter().enumerate() {
            for (j, x) in row.iter().enumerate() {
                if self.first_bad.is_none() && !x.is_finite() {
                    self.first_bad = Some(format!("{field}[{i}][{j}]"));
                }
            }
        }
    }

    fn scalar_at_index(&mut self, field: &str, index: usize, x: f64) {
        if self.first_bad.is_none() && !x.is_finite() {
            self.first_bad = Some(format!("{field}[{index}]"));
        }
    }
}
