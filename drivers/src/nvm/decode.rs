//! Reading an NVM image back into a [`BlockModel`], strictly (`docs/nvm.md` §2–§4): every
//! length, count, index and float is checked, and the error names the section, the field
//! and the byte offset. Never panics, whatever the bytes.

use super::image::{
    AccelSection, AxisMap, BlockModel, GyroSection, HEADER_LEN, ImageError, LAYOUT_VERSION, MAGIC,
    MAX_IMAGE_LEN, Metadata, Pendulosity, SetKind, SetReference, TemperatureRole,
    TemperatureTransfer, ThermalGroup, ThermalPolynomial, ThermalTarget, crc32c_parts, section,
};
use crate::board::ChannelCoefficients;
use crate::protocol::MAX_CHANNELS;

/// The highest polynomial order a thermal section may carry.
pub const MAX_THERMAL_ORDER: usize = 8;

/// The image's total length from its header (the first [`HEADER_LEN`] bytes), if they are a
/// header of this layout: what a reader of a slot needs before reading the rest.
pub fn image_len(header: &[u8]) -> Result<usize, ImageError> {
    check_header(header).map(|(len, _)| len)
}

/// Magic, layout version, body length; returns (total length, section count).
fn check_header(bytes: &[u8]) -> Result<(usize, u16), ImageError> {
    let at = |offset, what: String| ImageError { offset, what };
    if bytes.len() < HEADER_LEN {
        return Err(at(
            0,
            format!(
                "{} bytes, shorter than the {HEADER_LEN}-byte header",
                bytes.len()
            ),
        ));
    }
    if bytes[0..4] != MAGIC {
        return Err(at(
            0,
            format!(
                "magic {:02X?} is not \"SCNV\" (no image, or an erased slot)",
                &bytes[0..4]
            ),
        ));
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != LAYOUT_VERSION {
        return Err(at(
            4,
            format!("layout version {version}; this reader reads version {LAYOUT_VERSION}"),
        ));
    }
    let sections = u16::from_le_bytes([bytes[6], bytes[7]]);
    let body_len = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
    let total = HEADER_LEN.saturating_add(body_len);
    if total > MAX_IMAGE_LEN {
        return Err(at(
            8,
            format!(
                "body length {body_len}: the image would exceed a slot ({MAX_IMAGE_LEN} bytes)"
            ),
        ));
    }
    Ok((total, sections))
}

/// Decodes a whole image (exactly its header's length). Checks the header, the CRC-32C,
/// every section, and that the sections fit together (a thermal group has its temperature
/// sensor, a channel or axis index is on the board).
pub fn decode(bytes: &[u8]) -> Result<BlockModel, ImageError> {
    let (total, section_count) = check_header(bytes)?;
    if bytes.len() != total {
        return Err(ImageError {
            offset: 8,
            what: format!(
                "the header says {total} bytes, the image has {}",
                bytes.len()
            ),
        });
    }
    let stored = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]);
    let computed = crc32c_parts(&[&bytes[..12], &bytes[HEADER_LEN..]]);
    if stored != computed {
        return Err(ImageError {
            offset: 12,
            what: format!(
                "CRC-32C 0x{stored:08X} in the header, the image's is 0x{computed:08X} (damaged)"
            ),
        });
    }
    let mut parts = Parts::default();
    let mut r = Reader {
        bytes,
        pos: HEADER_LEN,
        end: total,
        section: "header",
    };
    for _ in 0..section_count {
        let id = u16::from_le_bytes(r.take::<2>("section id")?);
        let len = u32::from_le_bytes(r.take::<4>("section length")?) as usize;
        let start = r.pos;
        if len > total - start {
            return Err(r.error(format!(
                "section 0x{id:02X} is {len} bytes, {} are left",
                total - start
            )));
        }
        let mut s = Reader {
            bytes,
            pos: start,
            end: start + len,
            section: section_name(id),
        };
        parts.read(id, &mut s)?;
        s.finish()?;
        r.pos = start + len;
    }
    r.section = "image";
    r.finish()?;
    parts.assemble()
}

fn section_name(id: u16) -> &'static str {
    match id {
        section::CHANNELS => "channels",
        section::AXES => "axes",
        section::ACCELEROMETERS => "accelerometers",
        section::GYROS => "gyros",
        section::THERMAL => "thermal",
        section::TEMPERATURE_SENSORS => "temperature sensors",
        section::METADATA => "metadata",
        _ => "unknown section",
    }
}

/// The sections read so far.
#[derive(Default)]
struct Parts {
    channels: Option<Vec<ChannelCoefficients>>,
    axes: Option<(AxisMap, usize)>,
    accelerometers: Option<AccelSection>,
    gyros: Option<GyroSection>,
    thermal: Vec<(ThermalGroup, usize)>,
    temperature_sensors: Option<(Vec<TemperatureTransfer>, usize)>,
    metadata: Option<Metadata>,
}

impl Parts {
    fn read(&mut self, id: u16, r: &mut Reader<'_>) -> Result<(), ImageError> {
        let once = |present: bool, r: &Reader<'_>| {
            if present {
                Err(r.error(format!("a second {} section", r.section)))
            } else {
                Ok(())
            }
        };
        match id {
            section::CHANNELS => {
                once(self.channels.is_some(), r)?;
                let count = usize::from(r.u8("count")?);
                if count > MAX_CHANNELS {
                    return Err(r.error(format!("count {count}, at most {MAX_CHANNELS}")));
                }
                let mut channels = Vec::with_capacity(count);
                for i in 0..count {
                    channels.push(ChannelCoefficients {
                        offset_v: r.finite(&format!("channel {i} offset_v"))?,
                        gain: r.finite(&format!("channel {i} gain"))?,
                    });
                    if channels[i].gain == 0.0 {
                        return Err(r.error(format!("channel {i} gain is 0")));
                    }
                }
                self.channels = Some(channels);
            }
            section::AXES => {
                once(self.axes.is_some(), r)?;
                let at = r.pos;
                let mut axes = AxisMap {
                    channel: [0; 6],
                    units_per_v: [0.0; 6],
                };
                for k in 0..6 {
                    axes.channel[k] = r.u8(&format!("axis {k} channel"))?;
                    axes.units_per_v[k] = r.finite(&format!("axis {k} units_per_v"))?;
                }
                self.axes = Some((axes, at));
            }
            section::ACCELEROMETERS => {
                once(self.accelerometers.is_some(), r)?;
                let flags = r.u8("flags")?;
                if flags > 1 {
                    return Err(r.error(format!("flags 0x{flags:02X}: only bit 0 is defined")));
                }
                let bias_mps2 = r.vector("b")?;
                let scale_misalignment = r.matrix("S")?;
                let pendulosity = if flags == 1 {
                    let chi_s2_per_m = r.vector("chi")?;
                    let mut perpendicular_axis = [0u8; 3];
                    for (i, p) in perpendicular_axis.iter_mut().enumerate() {
                        *p = r.u8("perpendicular axis")?;
                        if *p > 2 || usize::from(*p) == i {
                            return Err(r.error(format!(
                                "axis {i}'s perpendicular axis is {p}: not another of 0, 1, 2"
                            )));
                        }
                    }
                    Some(Pendulosity {
                        chi_s2_per_m,
                        perpendicular_axis,
                    })
                } else {
                    None
                };
                self.accelerometers = Some(AccelSection {
                    bias_mps2,
                    scale_misalignment,
                    pendulosity,
                });
            }
            section::GYROS => {
                once(self.gyros.is_some(), r)?;
                self.gyros = Some(GyroSection {
                    bias_rad_s: r.vector("b")?,
                    scale_misalignment: r.matrix("M")?,
                    g_sensitivity_rad_s_per_mps2: r.matrix("G")?,
                });
            }
            section::THERMAL => {
                let at = r.pos;
                let code = r.u8("group")?;
                let target = ThermalTarget::from_code(code)
                    .ok_or_else(|| r.error(format!("group {code} is not 1, 2 or 3")))?;
                if self.thermal.iter().any(|(g, _)| g.target == target) {
                    return Err(r.error(format!("a second {} group", target.name())));
                }
                let code = r.u8("index sensor")?;
                let index = TemperatureRole::from_code(code)
                    .ok_or_else(|| r.error(format!("index sensor {code} is not 0 or 1")))?;
                let t0_c = r.finite("t0_c")?;
                let range_c = [r.finite("range min")?, r.finite("range max")?];
                let margin_c = r.finite("margin_c")?;
                if range_c[0] > range_c[1] || margin_c < 0.0 {
                    return Err(r.error(format!(
                        "range {} … {} °C, margin {margin_c} °C: not a range",
                        range_c[0], range_c[1]
                    )));
                }
                let count = usize::from(u16::from_le_bytes(r.take::<2>("count")?));
                let mut polynomials = Vec::with_capacity(count.min(256));
                for k in 0..count {
                    let t = u16::from_le_bytes(r.take::<2>("target")?);
                    if polynomials
                        .last()
                        .is_some_and(|p: &ThermalPolynomial| p.target >= t)
                    {
                        return Err(r.error(format!(
                            "polynomial {k}: target {t} is not above the previous one"
                        )));
                    }
                    let order = usize::from(r.u8("order")?);
                    if order > MAX_THERMAL_ORDER {
                        return Err(r.error(format!(
                            "polynomial {k} (target {t}): order {order}, at most {MAX_THERMAL_ORDER}"
                        )));
                    }
                    let mut coefficients = Vec::with_capacity(order + 1);
                    for j in 0..=order {
                        coefficients.push(r.finite(&format!("target {t} c{j}"))?);
                    }
                    polynomials.push(ThermalPolynomial {
                        target: t,
                        coefficients,
                    });
                }
                let group = ThermalGroup {
                    target,
                    index,
                    t0_c,
                    range_c,
                    margin_c,
                    polynomials,
                };
                self.thermal.push((group, at));
            }
            section::TEMPERATURE_SENSORS => {
                once(self.temperature_sensors.is_some(), r)?;
                let at = r.pos;
                let count = usize::from(r.u8("count")?);
                let mut sensors: Vec<TemperatureTransfer> = Vec::with_capacity(count);
                for k in 0..count {
                    let code = r.u8("role")?;
                    let role = TemperatureRole::from_code(code)
                        .ok_or_else(|| r.error(format!("sensor {k}: role {code} is not 0 or 1")))?;
                    if sensors.iter().any(|s| s.role == role) {
                        return Err(r.error(format!("sensor {k}: a second sensor of role {code}")));
                    }
                    let channel = r.u8("channel")?;
                    let calibrated = match r.u8("calibrated")? {
                        0 => false,
                        1 => true,
                        other => {
                            return Err(
                                r.error(format!("sensor {k}: calibrated is {other}, not 0 or 1"))
                            );
                        }
                    };
                    let v0_v = r.finite("v0_v")?;
                    let order = usize::from(r.u8("order")?);
                    if !(1..=2).contains(&order) {
                        return Err(r.error(format!("sensor {k}: order {order}, not 1 or 2")));
                    }
                    let mut coefficients = Vec::with_capacity(order + 1);
                    for j in 0..=order {
                        coefficients.push(r.finite(&format!("sensor {k} a{j}"))?);
                    }
                    let range_v = [r.finite("range min")?, r.finite("range max")?];
                    sensors.push(TemperatureTransfer {
                        role,
                        channel,
                        calibrated,
                        v0_v,
                        coefficients,
                        range_v,
                    });
                }
                self.temperature_sensors = Some((sensors, at));
            }
            section::METADATA => {
                once(self.metadata.is_some(), r)?;
                let serial = r.text("serial")?;
                if serial.is_empty() {
                    return Err(r.error("serial is empty".to_owned()));
                }
                let station_id = r.text("station_id")?;
                let software_version = r.text("software_version")?;
                let calibrated_at = r.text("calibrated_at")?;
                let run_id = i64::from_le_bytes(r.take::<8>("run_id")?);
                let count = usize::from(r.u8("set count")?);
                let mut sets: Vec<SetReference> = Vec::with_capacity(count);
                for k in 0..count {
                    let code = r.u8("set kind")?;
                    let kind = SetKind::from_code(code)
                        .ok_or_else(|| r.error(format!("set {k}: kind {code} is not 1–4")))?;
                    if sets.iter().any(|s| s.kind == kind) {
                        return Err(r.error(format!("set {k}: a second {} set", kind.name())));
                    }
                    sets.push(SetReference {
                        kind,
                        set_id: i64::from_le_bytes(r.take::<8>("set_id")?),
                        run_id: i64::from_le_bytes(r.take::<8>("set run_id")?),
                        sha256: r.take::<32>("sha256")?,
                    });
                }
                self.metadata = Some(Metadata {
                    serial,
                    station_id,
                    software_version,
                    calibrated_at,
                    run_id,
                    sets,
                });
            }
            id if id >= 0x100 => r.pos = r.end,
            id => {
                return Err(r.error(format!(
                    "section id 0x{id:02X} is not one layout version {LAYOUT_VERSION} defines \
                     (ids below 0x100 must be understood)"
                )));
            }
        }
        Ok(())
    }

    fn assemble(self) -> Result<BlockModel, ImageError> {
        let missing = |name: &str| ImageError {
            offset: HEADER_LEN,
            what: format!("no {name} section (it is mandatory)"),
        };
        let channels = self.channels.ok_or_else(|| missing("channels"))?;
        let (axes, axes_at) = self.axes.ok_or_else(|| missing("axes"))?;
        let metadata = self.metadata.ok_or_else(|| missing("metadata"))?;
        let n = channels.len();
        if let Some(k) = (0..6).find(|&k| usize::from(axes.channel[k]) >= n) {
            return Err(ImageError {
                offset: axes_at,
                what: format!(
                    "axes: axis {k} is on channel {}, the channels section has {n}",
                    axes.channel[k]
                ),
            });
        }
        let (temperature_sensors, sensors_at) = self.temperature_sensors.unwrap_or_default();
        if let Some(s) = temperature_sensors
            .iter()
            .find(|s| usize::from(s.channel) >= n)
        {
            return Err(ImageError {
                offset: sensors_at,
                what: format!(
                    "temperature sensors: channel {} is not among the {n} channels",
                    s.channel
                ),
            });
        }
        let mut thermal = Vec::with_capacity(self.thermal.len());
        for (group, at) in self.thermal {
            let error = |what: String| ImageError { offset: at, what };
            let name = group.target.name();
            if !temperature_sensors.iter().any(|s| s.role == group.index) {
                return Err(error(format!(
                    "thermal ({name}): indexed by temperature sensor {} which the image does not describe",
                    group.index as u8
                )));
            }
            let base_missing = match group.target {
                ThermalTarget::Accelerometers => self.accelerometers.is_none(),
                ThermalTarget::Gyros => self.gyros.is_none(),
                ThermalTarget::Channels => false,
            };
            if base_missing {
                return Err(error(format!(
                    "thermal ({name}): the image has no {name} section to vary"
                )));
            }
            let targets = group.target.target_count(n);
            if let Some(p) = group
                .polynomials
                .iter()
                .find(|p| usize::from(p.target) >= targets)
            {
                return Err(error(format!(
                    "thermal ({name}): target {} is not below {targets}",
                    p.target
                )));
            }
            thermal.push(group);
        }
        Ok(BlockModel {
            channels,
            axes,
            accelerometers: self.accelerometers,
            gyros: self.gyros,
            thermal,
            temperature_sensors,
            metadata,
        })
    }
}

/// Bounds-checked little-endian reader over one section.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    end: usize,
    section: &'static str,
}

impl Reader<'_> {
    fn error(&self, what: String) -> ImageError {
        ImageError {
            offset: self.pos,
            what: format!("{}: {what}", self.section),
        }
    }

    fn take<const N: usize>(&mut self, field: &str) -> Result<[u8; N], ImageError> {
        if self.end - self.pos < N {
            return Err(self.error(format!("{field}: the section ends early")));
        }
        let mut out = [0u8; N];
        out.copy_from_slice(&self.bytes[self.pos..self.pos + N]);
        self.pos += N;
        Ok(out)
    }

    fn u8(&mut self, field: &str) -> Result<u8, ImageError> {
        self.take::<1>(field).map(|[b]| b)
    }

    fn finite(&mut self, field: &str) -> Result<f64, ImageError> {
        let at = self.pos;
        let v = f64::from_le_bytes(self.take::<8>(field)?);
        if v.is_finite() {
            Ok(v)
        } else {
            self.pos = at;
            Err(self.error(format!("{field} is {v}, not finite")))
        }
    }

    fn vector(&mut self, name: &str) -> Result<[f64; 3], ImageError> {
        const AXES: [&str; 3] = ["x", "y", "z"];
        let mut v = [0.0; 3];
        for (i, x) in v.iter_mut().enumerate() {
            *x = self.finite(&format!("{name}_{}", AXES[i]))?;
        }
        Ok(v)
    }

    fn matrix(&mut self, name: &str) -> Result<[[f64; 3]; 3], ImageError> {
        const AXES: [&str; 3] = ["x", "y", "z"];
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = self.finite(&format!("{name}_{}{}", AXES[i], AXES[j]))?;
            }
        }
        Ok(m)
    }

    fn text(&mut self, field: &str) -> Result<String, ImageError> {
        let len = usize::from(self.u8(field)?);
        if self.end - self.pos < len {
            return Err(self.error(format!("{field}: runs past the end of the section")));
        }
        let bytes = &self.bytes[self.pos..self.pos + len];
        let text = std::str::from_utf8(bytes)
            .map_err(|_| self.error(format!("{field}: not UTF-8")))?
            .to_owned();
        self.pos += len;
        Ok(text)
    }

    fn finish(&self) -> Result<(), ImageError> {
        match self.end - self.pos {
            0 => Ok(()),
            extra => Err(self.error(format!("{extra} bytes after its last field"))),
        }
    }
}
