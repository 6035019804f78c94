//! The NVM image's contents ([`BlockModel`]) and its encoding, `docs/nvm.md` §2–§4.
//!
//! ```text
//! image   = header ‖ section*                         at most MAX_IMAGE_LEN bytes
//! header  = magic "SCNV" ‖ layout_version u16 ‖ section_count u16 ‖ body_len u32 ‖ crc u32
//! section = id u16 ‖ len u32 ‖ body[len]
//! crc     = CRC-32C(header[0..12] ‖ sections)          (Castagnoli, check 0xE3069283)
//! ```
//!
//! Little-endian integers, IEEE-754 binary64 floats, texts as u8 length + UTF-8. Frames and
//! units: block frame (X, Y, Z right-handed), SI (m/s², rad/s, V, °C); matrices row-major,
//! row i = sensor i, as in the stored sets (`src/storage/sensor_model.rs`).

use std::fmt;

use crc::{CRC_32_ISCSI, Crc, Table};

use crate::board::ChannelCoefficients;

/// The image's first four bytes.
pub const MAGIC: [u8; 4] = *b"SCNV";
/// The layout this module writes and reads.
pub const LAYOUT_VERSION: u16 = 1;
/// Header bytes: magic, layout version, section count, body length, CRC.
pub const HEADER_LEN: usize = 16;
/// The most bytes one image (header included) may take: one slot's capacity.
pub const MAX_IMAGE_LEN: usize = 16 * 1024;

/// Section ids (`docs/nvm.md` §3). Ids below 0x100 are mandatory to understand: a reader
/// that does not know one refuses the image; ids from 0x100 up may be skipped.
pub mod section {
    /// Channel offsets and gains.
    pub const CHANNELS: u16 = 0x01;
    /// Which channel is which sensor axis, and its nominal scale.
    pub const AXES: u16 = 0x02;
    /// Accelerometer model.
    pub const ACCELEROMETERS: u16 = 0x03;
    /// Gyro model.
    pub const GYROS: u16 = 0x04;
    /// One thermal model group (repeated, at most once per group).
    pub const THERMAL: u16 = 0x05;
    /// Temperature sensors' transfer, volts → °C.
    pub const TEMPERATURE_SENSORS: u16 = 0x06;
    /// Where the model came from.
    pub const METADATA: u16 = 0x07;
}

static CRC32C: Crc<u32, Table<16>> = Crc::<u32, Table<16>>::new(&CRC_32_ISCSI);

/// CRC-32C (Castagnoli; reflected, polynomial 0x1EDC6F41, init and final XOR 0xFFFFFFFF):
/// the image's and protocol v2's chunk CRC.
pub fn crc32c(bytes: &[u8]) -> u32 {
    CRC32C.checksum(bytes)
}

/// A CRC-32C over several pieces, as if concatenated.
pub(crate) fn crc32c_parts(parts: &[&[u8]]) -> u32 {
    let mut digest = CRC32C.digest();
    for part in parts {
        digest.update(part);
    }
    digest.finalize()
}

/// What is wrong with an image: where (byte offset from the image's start) and what.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("NVM image, byte {offset}: {what}")]
pub struct ImageError {
    /// Byte offset in the image where the problem is.
    pub offset: usize,
    /// What is wrong, naming the section and field.
    pub what: String,
}

/// Everything a block needs to turn raw codes into calibrated outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockModel {
    /// Per channel, in channel order: corrected volts = (v_nominal − offset_v) / gain.
    pub channels: Vec<ChannelCoefficients>,
    /// The six sensor axes' channels and nominal scales.
    pub axes: AxisMap,
    /// The accelerometer model, if calibrated.
    pub accelerometers: Option<AccelSection>,
    /// The gyro model, if calibrated.
    pub gyros: Option<GyroSection>,
    /// Thermal polynomials, at most one group of each kind.
    pub thermal: Vec<ThermalGroup>,
    /// The temperature sensors' transfer (needed by the thermal groups and for the
    /// temperature outputs).
    pub temperature_sensors: Vec<TemperatureTransfer>,
    /// Where the model came from.
    pub metadata: Metadata,
}

/// Axis order ax, ay, az, gx, gy, gz: the board channel of each and its nominal scale
/// (m/s² per corrected volt for the accelerometers, rad/s per volt for the gyros).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap {
    /// Board channel index of each axis.
    pub channel: [u8; 6],
    /// Reading per corrected volt of each axis.
    pub units_per_v: [f64; 6],
}

/// f = S·a + b (+ χᵢ·aᵢ·a_⊥(i)): the accelerometer model, m/s².
#[derive(Debug, Clone, PartialEq)]
pub struct AccelSection {
    /// b, m/s².
    pub bias_mps2: [f64; 3],
    /// S, row-major, dimensionless.
    pub scale_misalignment: [[f64; 3]; 3],
    /// χ, s²/m, with each axis' ⊥ axis (0, 1, 2), where estimated.
    pub pendulosity: Option<Pendulosity>,
}

/// The pendulosity terms χᵢ·aᵢ·a_⊥(i).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulosity {
    /// χ, s²/m.
    pub chi_s2_per_m: [f64; 3],
    /// ⊥(i) for each axis i.
    pub perpendicular_axis: [u8; 3],
}

/// ω_meas = M·ω + b + G·a: the gyro model.
#[derive(Debug, Clone, PartialEq)]
pub struct GyroSection {
    /// b, rad/s.
    pub bias_rad_s: [f64; 3],
    /// M, row-major, dimensionless.
    pub scale_misalignment: [[f64; 3]; 3],
    /// G, (rad/s)/(m/s²), row-major.
    pub g_sensitivity_rad_s_per_mps2: [[f64; 3]; 3],
}

/// Which parameters a thermal group replaces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ThermalTarget {
    /// Targets 0–8 S (row-major), 9–11 b.
    Accelerometers = 1,
    /// Targets 0–8 M, 9–11 b, 12–20 G.
    Gyros = 2,
    /// Target 2i the offset of channel i, 2i+1 its gain.
    Channels = 3,
}

impl ThermalTarget {
    /// The group for a wire code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(Self::Accelerometers),
            2 => Some(Self::Gyros),
            3 => Some(Self::Channels),
            _ => None,
        }
    }

    /// How many targets the group has on a board of `channels` channels.
    pub fn target_count(self, channels: usize) -> usize {
        match self {
            Self::Accelerometers => 12,
            Self::Gyros => 21,
            Self::Channels => 2 * channels,
        }
    }

    /// The name of target `t`, as the stored thermal sets call the parameter (`S_xy`,
    /// `b_z`, `G_xx`, `ax.offset_v`), given the board's channel names.
    pub fn target_name(self, t: usize, channel_names: &[String]) -> Option<String> {
        const AXES: [&str; 3] = ["x", "y", "z"];
        let matrix = |m: &str, k: usize| format!("{m}_{}{}", AXES[k / 3], AXES[k % 3]);
        match (self, t) {
            (Self::Accelerometers, 0..9) => Some(matrix("S", t)),
            (Self::Accelerometers | Self::Gyros, 9..12) => Some(format!("b_{}", AXES[t - 9])),
            (Self::Gyros, 0..9) => Some(matrix("M", t)),
            (Self::Gyros, 12..21) => Some(matrix("G", t - 12)),
            (Self::Channels, t) => channel_names
                .get(t / 2)
                .map(|name| format!("{name}.{}", if t % 2 == 0 { "offset_v" } else { "gain" })),
            _ => None,
        }
    }

    /// The name used in messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::Accelerometers => "accelerometers",
            Self::Gyros => "gyros",
            Self::Channels => "channels",
        }
    }
}

/// Which temperature sensor indexes a group, or which a transfer is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum TemperatureRole {
    /// The sensor next to the accelerometers (also the board temperature).
    Accelerometers = 0,
    /// The sensor next to the gyros.
    Gyros = 1,
}

impl TemperatureRole {
    /// The role for a wire code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Accelerometers),
            1 => Some(Self::Gyros),
            _ => None,
        }
    }
}

/// One parameter as a polynomial in temperature: p(T) = Σⱼ cⱼ·(T − T0)ʲ.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalPolynomial {
    /// The parameter it replaces (numbering of [`ThermalTarget`]).
    pub target: u16,
    /// c0 … c_q, in the parameter's unit per °Cʲ.
    pub coefficients: Vec<f64>,
}

/// A thermal model group (the mid curve of `procedures::thermal`: hysteresis not applied).
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalGroup {
    /// What it replaces.
    pub target: ThermalTarget,
    /// The temperature that indexes it.
    pub index: TemperatureRole,
    /// T0, °C.
    pub t0_c: f64,
    /// The calibrated range [min, max], °C.
    pub range_c: [f64; 2],
    /// The accepted margin beyond it, °C; a temperature farther out is clamped to
    /// `range ± margin` and flagged (`docs/nvm.md` §5.4).
    pub margin_c: f64,
    /// The polynomials, ascending target, each target at most once.
    pub polynomials: Vec<ThermalPolynomial>,
}

/// A temperature sensor's transfer: T = Σⱼ aⱼ·(v − v0)ʲ, v its nominal volts.
#[derive(Debug, Clone, PartialEq)]
pub struct TemperatureTransfer {
    /// Which sensor.
    pub role: TemperatureRole,
    /// Its board channel.
    pub channel: u8,
    /// Whether the transfer was calibrated against a reference probe (else nominal).
    pub calibrated: bool,
    /// v0, V.
    pub v0_v: f64,
    /// a0 (°C), a1 (°C/V), … (1–3 coefficients).
    pub coefficients: Vec<f64>,
    /// The calibrated readings [min, max], V (nominal: the whole ADC range).
    pub range_v: [f64; 2],
}

/// What a set in the image is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum SetKind {
    /// A channel coefficient set.
    Channels = 1,
    /// An accelerometer set.
    Accelerometers = 2,
    /// A gyro set.
    Gyros = 3,
    /// A thermal set.
    Thermal = 4,
}

impl SetKind {
    /// The kind for a wire code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(Self::Channels),
            2 => Some(Self::Accelerometers),
            3 => Some(Self::Gyros),
            4 => Some(Self::Thermal),
            _ => None,
        }
    }

    /// Lower-case name, as the station stores it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Channels => "channels",
            Self::Accelerometers => "accelerometer",
            Self::Gyros => "gyro",
            Self::Thermal => "thermal",
        }
    }
}

/// One stored set the image was built from.
#[derive(Debug, Clone, PartialEq)]
pub struct SetReference {
    /// What it is.
    pub kind: SetKind,
    /// Its id in the station's database.
    pub set_id: i64,
    /// The run that produced it.
    pub run_id: i64,
    /// SHA-256 of the set's JSON as stored.
    pub sha256: [u8; 32],
}

/// Where the model came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Metadata {
    /// The block's serial number.
    pub serial: String,
    /// The station that built the image.
    pub station_id: String,
    /// strapcal's version.
    pub software_version: String,
    /// When the newest set was calibrated, RFC 3339 UTC.
    pub calibrated_at: String,
    /// The run the image was built for (the newest set's run).
    pub run_id: i64,
    /// The sets, at most one of each kind.
    pub sets: Vec<SetReference>,
}

impl Metadata {
    /// The set of `kind`, if the image has one.
    pub fn set(&self, kind: SetKind) -> Option<&SetReference> {
        self.sets.iter().find(|s| s.kind == kind)
    }
}

impl BlockModel {
    /// The image: header and sections (`docs/nvm.md` §2). Fails only if the model cannot be
    /// written faithfully (a text over 255 bytes, more than 32 channels, the image over
    /// [`MAX_IMAGE_LEN`]); [`super::decode`] of the result gives this model back.
    pub fn encode(&self) -> Result<Vec<u8>, ImageError> {
        let mut w = Writer::default();
        w.section(section::CHANNELS, |b| {
            b.len_u8(self.channels.len(), "channels: count")?;
            for c in &self.channels {
                b.f64(c.offset_v);
                b.f64(c.gain);
            }
            Ok(())
        })?;
        w.section(section::AXES, |b| {
            for k in 0..6 {
                b.u8(self.axes.channel[k]);
                b.f64(self.axes.units_per_v[k]);
            }
            Ok(())
        })?;
        if let Some(a) = &self.accelerometers {
            w.section(section::ACCELEROMETERS, |b| {
                b.u8(u8::from(a.pendulosity.is_some()));
                b.f64s(&a.bias_mps2);
                b.matrix(&a.scale_misalignment);
                if let Some(p) = &a.pendulosity {
                    b.f64s(&p.chi_s2_per_m);
                    b.bytes(&p.perpendicular_axis);
                }
                Ok(())
            })?;
        }
        if let Some(g) = &self.gyros {
            w.section(section::GYROS, |b| {
                b.f64s(&g.bias_rad_s);
                b.matrix(&g.scale_misalignment);
                b.matrix(&g.g_sensitivity_rad_s_per_mps2);
                Ok(())
            })?;
        }
        for group in &self.thermal {
            w.section(section::THERMAL, |b| {
                b.u8(group.target as u8);
                b.u8(group.index as u8);
                b.f64(group.t0_c);
                b.f64s(&group.range_c);
                b.f64(group.margin_c);
                let count = u16::try_from(group.polynomials.len())
                    .map_err(|_| b.error("thermal: more than 65535 polynomials".to_owned()))?;
                b.bytes(&count.to_le_bytes());
                for p in &group.polynomials {
                    b.bytes(&p.target.to_le_bytes());
                    let order = p.coefficients.len().saturating_sub(1);
                    b.len_u8(order, "thermal: polynomial order")?;
                    b.f64s(&p.coefficients);
                }
                Ok(())
            })?;
        }
        if !self.temperature_sensors.is_empty() {
            w.section(section::TEMPERATURE_SENSORS, |b| {
                b.len_u8(self.temperature_sensors.len(), "temperature sensors: count")?;
                for t in &self.temperature_sensors {
                    b.u8(t.role as u8);
                    b.u8(t.channel);
                    b.u8(u8::from(t.calibrated));
                    b.f64(t.v0_v);
                    b.len_u8(
                        t.coefficients.len().saturating_sub(1),
                        "temperature sensors: order",
                    )?;
                    b.f64s(&t.coefficients);
                    b.f64s(&t.range_v);
                }
                Ok(())
            })?;
        }
        w.section(section::METADATA, |b| {
            let m = &self.metadata;
            b.text(&m.serial, "metadata: serial")?;
            b.text(&m.station_id, "metadata: station_id")?;
            b.text(&m.software_version, "metadata: software_version")?;
            b.text(&m.calibrated_at, "metadata: calibrated_at")?;
            b.bytes(&m.run_id.to_le_bytes());
            b.len_u8(m.sets.len(), "metadata: set count")?;
            for s in &m.sets {
                b.u8(s.kind as u8);
                b.bytes(&s.set_id.to_le_bytes());
                b.bytes(&s.run_id.to_le_bytes());
                b.bytes(&s.sha256);
            }
            Ok(())
        })?;
        w.finish()
    }
}

/// Section writer: the body so far and the section count.
#[derive(Default)]
struct Writer {
    body: Vec<u8>,
    sections: u16,
}

impl Writer {
    fn section(
        &mut self,
        id: u16,
        fill: impl FnOnce(&mut Writer) -> Result<(), ImageError>,
    ) -> Result<(), ImageError> {
        let start = self.body.len();
        self.body.extend_from_slice(&id.to_le_bytes());
        self.body.extend_from_slice(&[0; 4]);
        fill(self)?;
        let len = (self.body.len() - start - 6) as u32;
        self.body[start + 2..start + 6].copy_from_slice(&len.to_le_bytes());
        self.sections += 1;
        Ok(())
    }

    fn error(&self, what: String) -> ImageError {
        ImageError {
            offset: HEADER_LEN + self.body.len(),
            what,
        }
    }

    fn u8(&mut self, v: u8) {
        self.body.push(v);
    }

    fn bytes(&mut self, v: &[u8]) {
        self.body.extend_from_slice(v);
    }

    fn f64(&mut self, v: f64) {
        self.body.extend_from_slice(&v.to_le_bytes());
    }

    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }

    fn matrix(&mut self, m: &[[f64; 3]; 3]) {
        for row in m {
            self.f64s(row);
        }
    }

    fn len_u8(&mut self, n: usize, what: &str) -> Result<(), ImageError> {
        let n = u8::try_from(n).map_err(|_| self.error(format!("{what}: {n} is over 255")))?;
        self.u8(n);
        Ok(())
    }

    fn text(&mut self, s: &str, what: &str) -> Result<(), ImageError> {
        self.len_u8(s.len(), what)?;
        self.bytes(s.as_bytes());
        Ok(())
    }

    fn finish(self) -> Result<Vec<u8>, ImageError> {
        let total = HEADER_LEN + self.body.len();
        if total > MAX_IMAGE_LEN {
            return Err(ImageError {
                offset: 0,
                what: format!("the image is {total} bytes, a slot holds {MAX_IMAGE_LEN}"),
            });
        }
        let mut image = Vec::with_capacity(total);
        image.extend_from_slice(&MAGIC);
        image.extend_from_slice(&LAYOUT_VERSION.to_le_bytes());
        image.extend_from_slice(&self.sections.to_le_bytes());
        image.extend_from_slice(&(self.body.len() as u32).to_le_bytes());
        let crc = crc32c_parts(&[&image, &self.body]);
        image.extend_from_slice(&crc.to_le_bytes());
        image.extend_from_slice(&self.body);
        Ok(image)
    }
}

/// A short account of the model, for logs: `8 channels, accelerometers, gyros, 3 thermal
/// groups, serial SB-0042, run 17`.
impl fmt::Display for BlockModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} channels", self.channels.len())?;
        if self.accelerometers.is_some() {
            write!(f, ", accelerometers")?;
        }
        if self.gyros.is_some() {
            write!(f, ", gyros")?;
        }
        if !self.thermal.is_empty() {
            write!(f, ", {} thermal groups", self.thermal.len())?;
        }
        write!(
            f,
            ", serial {}, run {}",
            self.metadata.serial, self.metadata.run_id
        )
    }
}
