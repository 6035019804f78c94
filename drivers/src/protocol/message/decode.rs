//! Payload decoding: type byte + little-endian body → typed messages, strictly.
//!
//! Every read is bounds-checked through [`Reader`]; a body that ends early or has bytes left
//! over is [`NackCode::BadLength`], a value outside its range [`NackCode::BadParameter`], a
//! type byte this side does not receive [`NackCode::UnknownMessage`].

use super::{
    MAX_CHANNELS, MAX_MODEL_CHUNK, MessageError, NackCode, Request, Response, SAMPLES_HEADER_LEN,
    msg,
};
use crate::SerialNumber;
use crate::board::{
    ChannelCoefficients, CompensatedSample, Identity, InputSource, ModelStatus, OutputMode, Sample,
    SlotStatus,
};
use crate::nvm::crc32c;
use crate::protocol::frame::MAX_PAYLOAD_LEN;
use crate::protocol::{PROTOCOL_VERSION, SUPPORTED_VERSIONS};

/// Bytes of one coefficient entry: offset_v f64 + gain f64.
const COEFFICIENT_LEN: usize = 16;

/// Decodes a request payload.
pub(super) fn request(payload: &[u8]) -> Result<Request, MessageError> {
    let mut r = Reader::new(payload)?;
    let request = match r.message_type {
        msg::IDENTIFY => Request::Identify,
        msg::START_STREAM => Request::StartStream,
        msg::STOP_STREAM => Request::StopStream,
        msg::READ_COEFFICIENTS => Request::ReadCoefficients,
        msg::CONFIGURE => Request::Configure {
            sample_rate_hz: r.u32()?,
            channel_mask: r.u32()?,
        },
        msg::SET_INPUT => {
            let channel_mask = r.u32()?;
            let code = r.u8()?;
            r.finish()?;
            let input = InputSource::from_code(code).ok_or_else(|| {
                r.error(
                    NackCode::BadParameter,
                    format!("input {code} is not 0, 1 or 2"),
                )
            })?;
            Request::SetInput {
                channel_mask,
                input,
            }
        }
        msg::WRITE_COEFFICIENTS => {
            let coefficients = coefficients(&mut r)?;
            check_coefficients(msg::WRITE_COEFFICIENTS, &coefficients, true)?;
            Request::WriteCoefficients(coefficients)
        }
        msg::MODEL_STATUS => Request::ModelStatus,
        msg::WRITE_MODEL => {
            let (slot, offset, data) = chunk(&mut r)?;
            Request::WriteModel { slot, offset, data }
        }
        msg::READ_MODEL => {
            let slot = r.u8()?;
            let offset = r.u32()?;
            let len = r.u16()?;
            r.finish()?;
            check_slot(&r, slot)?;
            check_chunk(msg::READ_MODEL, usize::from(len))?;
            Request::ReadModel { slot, offset, len }
        }
        msg::ACTIVATE_MODEL => {
            let slot = r.u8()?;
            let image_len = r.u32()?;
            let image_crc = r.u32()?;
            r.finish()?;
            check_slot(&r, slot)?;
            Request::ActivateModel {
                slot,
                image_len,
                image_crc,
            }
        }
        msg::SET_OUTPUT => {
            let code = r.u8()?;
            r.finish()?;
            let mode = OutputMode::from_code(code).ok_or_else(|| {
                r.error(
                    NackCode::BadParameter,
                    format!("output mode {code} is not 0 or 1"),
                )
            })?;
            Request::SetOutput(mode)
        }
        other => {
            return Err(r.error(
                NackCode::UnknownMessage,
                format!("0x{other:02x} is not a request type"),
            ));
        }
    };
    r.finish()?;
    Ok(request)
}

/// Decodes a response payload.
pub(super) fn response(payload: &[u8]) -> Result<Response, MessageError> {
    let mut r = Reader::new(payload)?;
    let response = match r.message_type {
        msg::ACK => Response::Ack { request: r.u8()? },
        msg::NACK => Response::Nack {
            request: r.u8()?,
            code: NackCode::from_code(r.u8()?),
        },
        msg::IDENTITY => Response::Identity(identity(&mut r)?),
        msg::SAMPLES => Response::Samples(samples(&mut r)?),
        msg::COEFFICIENTS => {
            let coefficients = coefficients(&mut r)?;
            check_coefficients(msg::COEFFICIENTS, &coefficients, false)?;
            Response::Coefficients(coefficients)
        }
        msg::MODEL_SLOTS => Response::ModelSlots(model_status(&mut r)?),
        msg::MODEL_DATA => {
            let (slot, offset, data) = chunk(&mut r)?;
            Response::ModelData { slot, offset, data }
        }
        msg::COMPENSATED => Response::Compensated(compensated(&mut r)?),
        other => {
            return Err(r.error(
                NackCode::UnknownMessage,
                format!("0x{other:02x} is not a response type"),
            ));
        }
    };
    r.finish()?;
    Ok(response)
}

/// Decodes an IDENTITY body. Every error names the field (`serial`, `firmware_version`,
/// `channel_count`, `adc_bits`, `adc_full_scale_v`, `max_sample_rate_hz`, `channel name k`,
/// `capabilities`) and says what is wrong with it. Version 1 ends after the channel names,
/// version 2 adds its capability list. A body of any other version is still read as version 1
/// (the host then refuses the version by name); if it does not read as version 1, the error
/// leads with the version.
fn identity(r: &mut Reader<'_>) -> Result<Identity, MessageError> {
    let protocol_version = r.u8().map_err(|e| in_field(e, "protocol_version"))?;
    identity_v1(r, protocol_version).map_err(|mut e| {
        if !SUPPORTED_VERSIONS.contains(&protocol_version) {
            e.reason = format!(
                "protocol version {protocol_version} (this station speaks versions 1 and \
                 {PROTOCOL_VERSION} only), and the body does not read as version 1: {}",
                e.reason
            );
        }
        e
    })
}

/// Prefixes `error`'s reason with the field it is about.
fn in_field(mut error: MessageError, field: &str) -> MessageError {
    error.reason = format!("{field}: {}", error.reason);
    error
}

fn identity_v1(r: &mut Reader<'_>, protocol_version: u8) -> Result<Identity, MessageError> {
    let serial_text = r.text("serial")?;
    let serial = SerialNumber::parse(serial_text).map_err(|e| {
        r.error(
            NackCode::BadParameter,
            format!("serial {serial_text:?}: {e}"),
        )
    })?;
    let firmware_version = r.text("firmware_version")?.to_owned();
    let channel_count = r.u8().map_err(|e| in_field(e, "channel_count"))?;
    let adc_bits = r.u8().map_err(|e| in_field(e, "adc_bits"))?;
    let adc_full_scale_v = r.f64().map_err(|e| in_field(e, "adc_full_scale_v"))?;
    let max_sample_rate_hz = r.u32().map_err(|e| in_field(e, "max_sample_rate_hz"))?;
    if usize::from(channel_count) > MAX_CHANNELS {
        return Err(r.error(
            NackCode::BadParameter,
            format!("channel_count: {channel_count} channels, at most {MAX_CHANNELS}"),
        ));
    }
    let mut channel_names = Vec::with_capacity(channel_count.into());
    for k in 0..channel_count {
        channel_names.push(r.text(&format!("channel name {k}"))?.to_owned());
    }
    let mut capabilities = Vec::new();
    if protocol_version == 2 {
        let count = usize::from(r.u8().map_err(|e| in_field(e, "capabilities"))?);
        for _ in 0..count {
            capabilities.push(r.u8().map_err(|e| in_field(e, "capabilities"))?);
        }
    }
    if r.remaining() > 0 {
        return Err(r.error(
            NackCode::BadLength,
            format!(
                "{} bytes after the last {} (channel_count is {channel_count})",
                r.remaining(),
                if protocol_version == 2 {
                    "capability"
                } else {
                    "channel name"
                }
            ),
        ));
    }
    let identity = Identity {
        protocol_version,
        serial,
        firmware_version,
        channel_count,
        adc_bits,
        adc_full_scale_v,
        max_sample_rate_hz,
        channel_names,
        capabilities,
    };
    check_identity(&identity)?;
    Ok(identity)
}

/// The IDENTITY rules of `docs/protocol.md`, shared by decoding and `Response::validate`.
pub(super) fn check_identity(identity: &Identity) -> Result<(), MessageError> {
    let bad = |reason: String| {
        Err(MessageError::new(
            msg::IDENTITY,
            NackCode::BadParameter,
            reason,
        ))
    };
    if identity.firmware_version.len() > 255 {
        return bad(format!(
            "firmware version is {} bytes, at most 255",
            identity.firmware_version.len()
        ));
    }
    if usize::from(identity.channel_count) > MAX_CHANNELS {
        return bad(format!(
            "channel_count: {} channels, at most {MAX_CHANNELS}",
            identity.channel_count
        ));
    }
    if identity.channel_names.len() != usize::from(identity.channel_count) {
        return bad(format!(
            "{} channel names for {} channels",
            identity.channel_names.len(),
            identity.channel_count
        ));
    }
    for (i, name) in identity.channel_names.iter().enumerate() {
        if name.is_empty() || name.len() > 255 || !name.bytes().all(|b| (0x20..=0x7E).contains(&b))
        {
            return bad(format!(
                "channel name {i}: {name:?} is not 1-255 printable ASCII characters"
            ));
        }
    }
    if !(2..=32).contains(&identity.adc_bits) {
        return bad(format!("adc_bits: {} is not in 2..=32", identity.adc_bits));
    }
    if !(identity.adc_full_scale_v.is_finite() && identity.adc_full_scale_v > 0.0) {
        return bad(format!(
            "adc_full_scale_v: {} is not a positive finite number",
            identity.adc_full_scale_v
        ));
    }
    if identity.max_sample_rate_hz == 0 {
        return bad("max_sample_rate_hz: 0, at least 1".to_owned());
    }
    if identity.protocol_version != 2 && !identity.capabilities.is_empty() {
        return bad(format!(
            "capabilities: a version 2 field, in an IDENTITY of version {}",
            identity.protocol_version
        ));
    }
    if identity.capabilities.len() > 255 {
        return bad(format!(
            "capabilities: {} codes, at most 255",
            identity.capabilities.len()
        ));
    }
    let len = identity_payload_len(identity);
    if len > MAX_PAYLOAD_LEN {
        return bad(format!(
            "IDENTITY payload would be {len} bytes, at most {MAX_PAYLOAD_LEN}"
        ));
    }
    Ok(())
}

/// Encoded IDENTITY payload length: type, version, serial, firmware, count, bits, f64, u32, names.
fn identity_payload_len(identity: &Identity) -> usize {
    let texts: usize = identity
        .channel_names
        .iter()
        .map(|name| 1 + name.len())
        .sum();
    let capabilities = if identity.protocol_version == 2 {
        1 + identity.capabilities.len()
    } else {
        0
    };
    2 + (1 + identity.serial.as_str().len())
        + (1 + identity.firmware_version.len())
        + 2
        + 8
        + 4
        + texts
        + capabilities
}

/// A model chunk body: slot u8, offset u32, len u16, data, crc u32 (CRC-32C of the body
/// before it). A CRC mismatch is [`NackCode::BadImage`].
fn chunk(r: &mut Reader<'_>) -> Result<(u8, u32, Vec<u8>), MessageError> {
    let body = r.body;
    let slot = r.u8()?;
    let offset = r.u32()?;
    let len = usize::from(r.u16()?);
    if r.remaining() != len + 4 {
        let reason = format!(
            "len {len} needs {} bytes of data and CRC, got {}",
            len + 4,
            r.remaining()
        );
        return Err(r.error(NackCode::BadLength, reason));
    }
    check_slot(r, slot)?;
    check_chunk(r.message_type, len)?;
    let data = r.body[..len].to_vec();
    r.body = &r.body[len..];
    let crc = r.u32()?;
    let computed = crc32c(&body[..7 + len]);
    if crc != computed {
        return Err(r.error(
            NackCode::BadImage,
            format!("chunk CRC-32C 0x{crc:08X}, the data's is 0x{computed:08X}"),
        ));
    }
    Ok((slot, offset, data))
}

fn check_slot(r: &Reader<'_>, slot: u8) -> Result<(), MessageError> {
    if slot > 1 {
        return Err(r.error(
            NackCode::BadParameter,
            format!("slot {slot} is not 0 (A) or 1 (B)"),
        ));
    }
    Ok(())
}

/// At most [`MAX_MODEL_CHUNK`] bytes in one model request or answer.
pub(super) fn check_chunk(message_type: u8, len: usize) -> Result<(), MessageError> {
    if len > MAX_MODEL_CHUNK {
        return Err(MessageError::new(
            message_type,
            NackCode::BadParameter,
            format!("chunk of {len} bytes, at most {MAX_MODEL_CHUNK}"),
        ));
    }
    Ok(())
}

fn model_status(r: &mut Reader<'_>) -> Result<ModelStatus, MessageError> {
    let active = match r.u8()? {
        0xFF => None,
        slot @ (0 | 1) => Some(slot),
        other => {
            return Err(r.error(
                NackCode::BadParameter,
                format!("active slot {other} is not 0, 1 or 0xFF"),
            ));
        }
    };
    let slot_capacity = r.u32()?;
    let max_chunk = r.u16()?;
    let mut slots = [SlotStatus::default(); 2];
    for slot in &mut slots {
        let valid = match r.u8()? {
            0 => false,
            1 => true,
            other => {
                return Err(r.error(
                    NackCode::BadParameter,
                    format!("slot valid flag {other} is not 0 or 1"),
                ));
            }
        };
        *slot = SlotStatus {
            valid,
            generation: r.u32()?,
            image_len: r.u32()?,
            image_crc: r.u32()?,
        };
    }
    if let Some(a) = active
        && !slots[usize::from(a)].valid
    {
        return Err(r.error(
            NackCode::BadParameter,
            format!("active slot {a} is not valid"),
        ));
    }
    Ok(ModelStatus {
        active,
        slot_capacity,
        max_chunk,
        slots,
    })
}

fn compensated(r: &mut Reader<'_>) -> Result<CompensatedSample, MessageError> {
    let sequence = r.u32()?;
    let timestamp_us = r.u64()?;
    let status = r.u8()?;
    let mut v = [0f32; 8];
    for x in &mut v {
        *x = f32::from_le_bytes(r.take::<4>()?);
    }
    Ok(CompensatedSample {
        sequence,
        timestamp_us,
        status,
        accel_mps2: [v[0], v[1], v[2]],
        rate_rad_s: [v[3], v[4], v[5]],
        temperature_c: [v[6], v[7]],
    })
}

fn samples(r: &mut Reader<'_>) -> Result<Sample, MessageError> {
    let body_len = r.remaining();
    if body_len < SAMPLES_HEADER_LEN || !(body_len - SAMPLES_HEADER_LEN).is_multiple_of(4) {
        return Err(r.error(
            NackCode::BadLength,
            format!("SAMPLES body is {body_len} bytes, not 12 + 4·n"),
        ));
    }
    let count = (body_len - SAMPLES_HEADER_LEN) / 4;
    if count > MAX_CHANNELS {
        return Err(r.error(
            NackCode::BadParameter,
            format!("{count} codes, at most {MAX_CHANNELS}"),
        ));
    }
    let sequence = r.u32()?;
    let timestamp_us = r.u64()?;
    let mut codes = Vec::with_capacity(count);
    for _ in 0..count {
        codes.push(r.u32()? as i32);
    }
    Ok(Sample {
        sequence,
        timestamp_us,
        codes,
    })
}

fn coefficients(r: &mut Reader<'_>) -> Result<Vec<ChannelCoefficients>, MessageError> {
    let count = usize::from(r.u8()?);
    if r.remaining() != count * COEFFICIENT_LEN {
        let reason = format!(
            "count {count} needs {} bytes of entries, got {}",
            count * COEFFICIENT_LEN,
            r.remaining()
        );
        return Err(r.error(NackCode::BadLength, reason));
    }
    let mut coefficients = Vec::with_capacity(count);
    for _ in 0..count {
        coefficients.push(ChannelCoefficients {
            offset_v: r.f64()?,
            gain: r.f64()?,
        });
    }
    Ok(coefficients)
}

/// At most [`MAX_CHANNELS`] entries, and (for WRITE_COEFFICIENTS) all finite.
pub(super) fn check_coefficients(
    message_type: u8,
    coefficients: &[ChannelCoefficients],
    require_finite: bool,
) -> Result<(), MessageError> {
    if coefficients.len() > MAX_CHANNELS {
        let reason = format!(
            "{} coefficient entries, at most {MAX_CHANNELS}",
            coefficients.len()
        );
        return Err(MessageError::new(
            message_type,
            NackCode::BadParameter,
            reason,
        ));
    }
    if require_finite
        && let Some(i) = coefficients
            .iter()
            .position(|c| !(c.offset_v.is_finite() && c.gain.is_finite()))
    {
        return Err(MessageError::new(
            message_type,
            NackCode::BadParameter,
            format!("entry {i} is not finite"),
        ));
    }
    Ok(())
}

/// Bounds-checked little-endian reader over a payload body.
struct Reader<'a> {
    message_type: u8,
    body: &'a [u8],
}

impl<'a> Reader<'a> {
    fn new(payload: &'a [u8]) -> Result<Self, MessageError> {
        match payload.split_first() {
            Some((&message_type, body)) => Ok(Self { message_type, body }),
            None => Err(MessageError::new(0, NackCode::BadLength, "empty payload")),
        }
    }

    fn error(&self, code: NackCode, reason: String) -> MessageError {
        MessageError::new(self.message_type, code, reason)
    }

    fn remaining(&self) -> usize {
        self.body.len()
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], MessageError> {
        match self.body.split_first_chunk::<N>() {
            Some((bytes, rest)) => {
                self.body = rest;
                Ok(*bytes)
            }
            None => Err(self.error(NackCode::BadLength, "body ends early".to_owned())),
        }
    }

    fn u8(&mut self) -> Result<u8, MessageError> {
        self.take::<1>().map(|[b]| b)
    }

    fn u16(&mut self) -> Result<u16, MessageError> {
        self.take().map(u16::from_le_bytes)
    }

    fn u32(&mut self) -> Result<u32, MessageError> {
        self.take().map(u32::from_le_bytes)
    }

    fn u64(&mut self) -> Result<u64, MessageError> {
        self.take().map(u64::from_le_bytes)
    }

    fn f64(&mut self) -> Result<f64, MessageError> {
        self.take().map(f64::from_le_bytes)
    }

    /// len u8 + UTF-8 text.
    fn text(&mut self, what: &str) -> Result<&'a str, MessageError> {
        let len = usize::from(self.u8().map_err(|e| in_field(e, what))?);
        if self.body.len() < len {
            return Err(self.error(
                NackCode::BadLength,
                format!("{what}: runs past the end of the body"),
            ));
        }
        let (bytes, rest) = self.body.split_at(len);
        self.body = rest;
        std::str::from_utf8(bytes)
            .map_err(|_| self.error(NackCode::BadParameter, format!("{what}: not UTF-8")))
    }

    fn finish(&self) -> Result<(), MessageError> {
        match self.body.len() {
            0 => Ok(()),
            extra => Err(self.error(
                NackCode::BadLength,
                format!("{extra} bytes after the end of the body"),
            )),
        }
    }
}
