//! Payload encoding: typed messages → type byte + little-endian body.
//!
//! Encoding never fails; counts and lengths that do not fit their `u8` field are cut (lists
//! to 255 entries, texts to 255 bytes on a character boundary). `validate` on the message
//! types reports such values beforehand.

use super::{Request, Response};
use crate::board::{ChannelCoefficients, CompensatedSample, Identity, ModelStatus, Sample};
use crate::nvm::crc32c;

/// Appends a request payload.
pub(super) fn request(request: &Request, out: &mut Vec<u8>) {
    out.push(request.message_type());
    match request {
        Request::Identify
        | Request::StartStream
        | Request::StopStream
        | Request::ReadCoefficients => {}
        Request::Configure {
            sample_rate_hz,
            channel_mask,
        } => {
            out.extend_from_slice(&sample_rate_hz.to_le_bytes());
            out.extend_from_slice(&channel_mask.to_le_bytes());
        }
        Request::SetInput {
            channel_mask,
            input,
        } => {
            out.extend_from_slice(&channel_mask.to_le_bytes());
            out.push(input.code());
        }
        Request::WriteCoefficients(coefficients) => put_coefficients(coefficients, out),
        Request::ModelStatus => {}
        Request::WriteModel { slot, offset, data } => put_chunk(*slot, *offset, data, out),
        Request::ReadModel { slot, offset, len } => {
            out.push(*slot);
            out.extend_from_slice(&offset.to_le_bytes());
            out.extend_from_slice(&len.to_le_bytes());
        }
        Request::ActivateModel {
            slot,
            image_len,
            image_crc,
        } => {
            out.push(*slot);
            out.extend_from_slice(&image_len.to_le_bytes());
            out.extend_from_slice(&image_crc.to_le_bytes());
        }
        Request::SetOutput(mode) => out.push(*mode as u8),
    }
}

/// slot u8, offset u32, len u16, data, crc u32 = CRC-32C of the body before it (the data
/// cut to 65535 bytes).
fn put_chunk(slot: u8, offset: u32, data: &[u8], out: &mut Vec<u8>) {
    let start = out.len();
    let data = &data[..data.len().min(usize::from(u16::MAX))];
    out.push(slot);
    out.extend_from_slice(&offset.to_le_bytes());
    out.extend_from_slice(&(data.len() as u16).to_le_bytes());
    out.extend_from_slice(data);
    let crc = crc32c(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

fn put_model_status(status: &ModelStatus, out: &mut Vec<u8>) {
    out.push(status.active.unwrap_or(0xFF));
    out.extend_from_slice(&status.slot_capacity.to_le_bytes());
    out.extend_from_slice(&status.max_chunk.to_le_bytes());
    for slot in &status.slots {
        out.push(u8::from(slot.valid));
        out.extend_from_slice(&slot.generation.to_le_bytes());
        out.extend_from_slice(&slot.image_len.to_le_bytes());
        out.extend_from_slice(&slot.image_crc.to_le_bytes());
    }
}

fn put_compensated(sample: &CompensatedSample, out: &mut Vec<u8>) {
    out.extend_from_slice(&sample.sequence.to_le_bytes());
    out.extend_from_slice(&sample.timestamp_us.to_le_bytes());
    out.push(sample.status);
    let values = sample
        .accel_mps2
        .iter()
        .chain(&sample.rate_rad_s)
        .chain(&sample.temperature_c);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Appends a response payload.
pub(super) fn response(response: &Response, out: &mut Vec<u8>) {
    out.push(response.message_type());
    match response {
        Response::Ack { request } => out.push(*request),
        Response::Nack { request, code } => out.extend_from_slice(&[*request, code.code()]),
        Response::Identity(identity) => put_identity(identity, out),
        Response::Samples(sample) => put_samples(sample, out),
        Response::Coefficients(coefficients) => put_coefficients(coefficients, out),
        Response::ModelSlots(status) => put_model_status(status, out),
        Response::ModelData { slot, offset, data } => put_chunk(*slot, *offset, data, out),
        Response::Compensated(sample) => put_compensated(sample, out),
    }
}

fn put_identity(identity: &Identity, out: &mut Vec<u8>) {
    out.push(identity.protocol_version);
    put_text(identity.serial.as_str(), out);
    put_text(&identity.firmware_version, out);
    let names = &identity.channel_names[..identity.channel_names.len().min(255)];
    out.push(names.len() as u8);
    out.push(identity.adc_bits);
    out.extend_from_slice(&identity.adc_full_scale_v.to_le_bytes());
    out.extend_from_slice(&identity.max_sample_rate_hz.to_le_bytes());
    for name in names {
        put_text(name, out);
    }
    if identity.protocol_version == 2 {
        let caps = &identity.capabilities[..identity.capabilities.len().min(255)];
        out.push(caps.len() as u8);
        out.extend_from_slice(caps);
    }
}

fn put_samples(sample: &Sample, out: &mut Vec<u8>) {
    out.reserve(super::SAMPLES_HEADER_LEN + 4 * sample.codes.len());
    out.extend_from_slice(&sample.sequence.to_le_bytes());
    out.extend_from_slice(&sample.timestamp_us.to_le_bytes());
    for code in &sample.codes {
        out.extend_from_slice(&code.to_le_bytes());
    }
}

fn put_coefficients(coefficients: &[ChannelCoefficients], out: &mut Vec<u8>) {
    let coefficients = &coefficients[..coefficients.len().min(255)];
    out.push(coefficients.len() as u8);
    for c in coefficients {
        out.extend_from_slice(&c.offset_v.to_le_bytes());
        out.extend_from_slice(&c.gain.to_le_bytes());
    }
}

/// Length-prefixed text: len u8, then the bytes (cut to 255 on a character boundary).
fn put_text(text: &str, out: &mut Vec<u8>) {
    let mut end = text.len().min(255);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out.push(end as u8);
    out.extend_from_slice(&text.as_bytes()[..end]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::msg;

    #[test]
    fn configure_layout() {
        let mut out = Vec::new();
        request(
            &Request::Configure {
                sample_rate_hz: 1000,
                channel_mask: 0x3F,
            },
            &mut out,
        );
        assert_eq!(out, [msg::CONFIGURE, 0xE8, 0x03, 0, 0, 0x3F, 0, 0, 0]);
    }

    #[test]
    fn long_text_is_cut_on_a_character_boundary() {
        let mut out = Vec::new();
        put_text(&"é".repeat(200), &mut out);
        assert_eq!(out[0], 254);
        assert!(std::str::from_utf8(&out[1..]).is_ok());
    }
}
