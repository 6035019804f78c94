//! The strapcal block's object dictionary layout: which object carries which part of board
//! protocol v1, and how values are encoded. Shared by the host ([`crate::can::CanBoard`]) and
//! the simulated node ([`crate::mock::canopen_node`]); `docs/protocol.md` §9 and
//! `docs/strapcal-block.eds` describe the same layout.
//!
//! | index:sub | name | type | access | v1 request |
//! |---|---|---|---|---|
//! | 0x1000:0 | device type | UNSIGNED32 | ro | – |
//! | 0x1001:0 | error register | UNSIGNED8 | ro | – |
//! | 0x1008:0 | device name | VISIBLE_STRING | ro | – |
//! | 0x100A:0 | software version | VISIBLE_STRING | ro | IDENTIFY (firmware) |
//! | 0x1017:0 | producer heartbeat time, ms | UNSIGNED16 | rw | – |
//! | 0x1018:1–4 | vendor, product, revision, serial (FNV-1a of 0x2000) | UNSIGNED32 | ro | IDENTIFY |
//! | 0x2000:0 | serial number text | VISIBLE_STRING | ro | IDENTIFY (serial) |
//! | 0x2001:1–5 | protocol version, channels, ADC bits, full scale V, max rate Hz | U8 U8 U8 REAL64 U32 | ro | IDENTIFY |
//! | 0x2002:1–n | channel names | VISIBLE_STRING | ro | IDENTIFY |
//! | 0x2100:1, 2 | sample rate Hz, channel mask (writing sub 2 applies both) | UNSIGNED32 | rw | CONFIGURE |
//! | 0x2101:1, 2 | channel mask, input 0/1/2 (writing sub 2 applies) | U32, U8 | rw | SET_INPUT |
//! | 0x2102:0 | stream control: 1 start, 0 stop (node must be operational) | UNSIGNED8 | rw | START/STOP_STREAM |
//! | 0x2200:1–n | coefficients: offset_v REAL64 ‖ gain REAL64, LE (16 bytes, segmented) | DOMAIN | rw | READ_COEFFICIENTS |
//! | 0x1800–0x1803, 0x1A00–0x1A03 | TPDO communication and mapping parameters | records | ro | SAMPLES |
//! | 0x2300:0, 0x2301:1–8 | sample-set counter U8, channel codes INTEGER24 (PDO-mapped) | | ro | SAMPLES |
//! | 0x2201:0 | store coefficients: write "save" (0x65766173) to commit all staged subs | UNSIGNED32 | wo | WRITE_COEFFICIENTS |
//! | 0x2400:1 | model image to write: the NVM image into the inactive slot; reads back what is there | DOMAIN | rw | WRITE_MODEL / READ_MODEL (v2) |
//! | 0x2400:2 | activate: the image's CRC-32C commits the written slot | UNSIGNED32 | wo | ACTIVATE_MODEL (v2) |
//! | 0x2400:3 | the active image | DOMAIN | ro | READ_MODEL (v2) |
//! | 0x2400:4 | model status: the MODEL_SLOTS body | DOMAIN | ro | MODEL_STATUS (v2) |
//! | 0x2103:0 | output mode: 0 raw codes, 1 compensated (written while not streaming) | UNSIGNED8 | rw | SET_OUTPUT (v2) |
//! | 0x2310:1–3, 0x2311:1–3 | specific force m/s², angular rate rad/s, block frame (PDO-mapped) | REAL32 | ro | COMPENSATED (v2) |
//! | 0x2312:1–2, 0x2313:0 | accelerometer, gyro temperature in 0.01 °C; compensation status | INTEGER16, U8 | ro | COMPENSATED (v2) |
//!
//! In compensated output the TPDO mapping objects read [`tpdo_mapping_compensated`]
//! ([`super::pdo_compensated`]); in raw output, [`tpdo_mapping`].

use crate::board::ChannelCoefficients;

/// 0x1000 device type.
pub const DEVICE_TYPE: u16 = 0x1000;
/// 0x1001 error register.
pub const ERROR_REGISTER: u16 = 0x1001;
/// 0x1008 manufacturer device name.
pub const DEVICE_NAME: u16 = 0x1008;
/// 0x100A manufacturer software version.
pub const SOFTWARE_VERSION: u16 = 0x100A;
/// 0x1017 producer heartbeat time (ms).
pub const HEARTBEAT_TIME: u16 = 0x1017;
/// 0x1018 identity object.
pub const IDENTITY: u16 = 0x1018;
/// 0x2000 serial number as text.
pub const SERIAL_TEXT: u16 = 0x2000;
/// 0x2001 board information record.
pub const BOARD_INFO: u16 = 0x2001;
/// 0x2002 channel names array.
pub const CHANNEL_NAMES: u16 = 0x2002;
/// 0x2100 configuration record (rate, mask).
pub const CONFIGURATION: u16 = 0x2100;
/// 0x2101 input selection record (mask, input).
pub const INPUT_SELECTION: u16 = 0x2101;
/// 0x2102 stream control.
pub const STREAM_CONTROL: u16 = 0x2102;
/// 0x2200 coefficient table.
pub const COEFFICIENTS: u16 = 0x2200;
/// 0x2201 store coefficients.
pub const STORE_COEFFICIENTS: u16 = 0x2201;
/// 0x1800 + k: TPDO k+1 communication parameters (COB-ID, transmission type 0xFE).
pub const TPDO_COMMUNICATION: u16 = 0x1800;
/// 0x1A00 + k: TPDO k+1 mapping parameters.
pub const TPDO_MAPPING: u16 = 0x1A00;
/// 0x2400 the model image record (protocol v2 boards, `docs/protocol.md` §9.6).
pub const MODEL_IMAGE: u16 = 0x2400;
/// 0x2400:1 the image to write (DOMAIN rw).
pub const MODEL_WRITE: u8 = 1;
/// 0x2400:2 activate the written image: its CRC-32C (UNSIGNED32 wo).
pub const MODEL_ACTIVATE: u8 = 2;
/// 0x2400:3 the active image (DOMAIN ro).
pub const MODEL_ACTIVE: u8 = 3;
/// 0x2400:4 the slots, as protocol v2's MODEL_SLOTS body (DOMAIN ro).
pub const MODEL_SLOTS: u8 = 4;

/// 0x2103 output mode (protocol v2): 0 raw codes, 1 compensated outputs.
pub const OUTPUT_MODE: u16 = 0x2103;
/// 0x2310:1–3 compensated specific force x, y, z, REAL32 m/s² (PDO-mapped).
pub const COMPENSATED_ACCEL: u16 = 0x2310;
/// 0x2311:1–3 compensated angular rate x, y, z, REAL32 rad/s (PDO-mapped).
pub const COMPENSATED_RATE: u16 = 0x2311;
/// 0x2312:1–2 accelerometer and gyro temperature, INTEGER16 in 0.01 °C (PDO-mapped).
pub const COMPENSATED_TEMPERATURE: u16 = 0x2312;
/// 0x2313:0 compensation status bits, UNSIGNED8 (PDO-mapped).
pub const COMPENSATION_STATUS: u16 = 0x2313;

/// The mapping entries of TPDO `k` (0-based) in compensated output
/// (`super::pdo_compensated`'s layout).
pub fn tpdo_mapping_compensated(k: usize) -> Vec<u32> {
    let entry = |index: u16, sub: u32, bits: u32| u32::from(index) << 16 | sub << 8 | bits;
    match k {
        0 => vec![
            entry(COMPENSATED_ACCEL, 1, 32),
            entry(COMPENSATED_ACCEL, 2, 32),
        ],
        1 => vec![
            entry(COMPENSATED_ACCEL, 3, 32),
            entry(COMPENSATED_RATE, 1, 32),
        ],
        2 => vec![
            entry(COMPENSATED_RATE, 2, 32),
            entry(COMPENSATED_RATE, 3, 32),
        ],
        _ => vec![
            entry(SAMPLE_COUNTER, 0, 8),
            entry(COMPENSATION_STATUS, 0, 8),
            entry(COMPENSATED_TEMPERATURE, 1, 16),
            entry(COMPENSATED_TEMPERATURE, 2, 16),
        ],
    }
}

/// 0x2300 sample-set counter (PDO-mapped; reads 0 over SDO).
pub const SAMPLE_COUNTER: u16 = 0x2300;
/// 0x2301:1–8 channel codes, INTEGER24 (PDO-mapped; read 0 over SDO).
pub const CHANNEL_CODES: u16 = 0x2301;

/// The mapping entries (index << 16 | sub << 8 | bits) of TPDO `k` (0-based), all channels on.
pub fn tpdo_mapping(k: usize) -> [u32; 3] {
    let code = |channel: usize| u32::from(CHANNEL_CODES) << 16 | (channel as u32 + 1) << 8 | 24;
    [
        u32::from(SAMPLE_COUNTER) << 16 | 8,
        code(2 * k),
        code(2 * k + 1),
    ]
}

/// The "save" signature (CiA 301 0x1010 convention) that commits staged coefficients.
pub const SAVE_SIGNATURE: u32 = 0x6576_6173;
/// Vendor id in 0x1018:1. Not a CiA-registered id: a placeholder for the simulated block.
pub const VENDOR_ID: u32 = 0x0053_5443;
/// Product code in 0x1018:2.
pub const PRODUCT_CODE: u32 = 0x0000_0A30;
/// Revision number in 0x1018:3: protocol v1 mapping, revision 1.
pub const REVISION: u32 = 0x0001_0001;

/// 0x1018:4, the numeric serial: FNV-1a (32-bit) of the serial text in 0x2000.
pub fn serial_number_u32(serial: &str) -> u32 {
    serial.bytes().fold(0x811C_9DC5u32, |h, b| {
        (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
    })
}

/// One coefficient entry's 16 bytes: offset_v then gain, REAL64 little-endian.
pub fn encode_coefficients(c: &ChannelCoefficients) -> [u8; 16] {
    let mut out = [0; 16];
    out[..8].copy_from_slice(&c.offset_v.to_le_bytes());
    out[8..].copy_from_slice(&c.gain.to_le_bytes());
    out
}

/// Decodes a coefficient entry, if it is 16 bytes.
pub fn decode_coefficients(bytes: &[u8]) -> Option<ChannelCoefficients> {
    let offset = <[u8; 8]>::try_from(bytes.get(..8)?).ok()?;
    let gain = <[u8; 8]>::try_from(bytes.get(8..)?).ok()?;
    Some(ChannelCoefficients {
        offset_v: f64::from_le_bytes(offset),
        gain: f64::from_le_bytes(gain),
    })
}

/// A short name of an object, for messages.
pub fn object_name(index: u16, sub: u8) -> String {
    let name = match index {
        DEVICE_TYPE => "device type",
        SOFTWARE_VERSION => "software version",
        HEARTBEAT_TIME => "heartbeat time",
        IDENTITY => "identity",
        SERIAL_TEXT => "serial number",
        BOARD_INFO => "board information",
        CHANNEL_NAMES => "channel names",
        CONFIGURATION => "configuration",
        INPUT_SELECTION => "input selection",
        STREAM_CONTROL => "stream control",
        COEFFICIENTS => "coefficient table",
        STORE_COEFFICIENTS => "store coefficients",
        MODEL_IMAGE => "model image",
        OUTPUT_MODE => "output mode",
        _ => "object",
    };
    format!("0x{index:04X}:{sub:02X} ({name})")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_are_bit_exact_and_the_serial_hash_is_fnv1a() {
        let c = ChannelCoefficients {
            offset_v: -1.234_567_890_123e-3,
            gain: 1.000_012_3,
        };
        assert_eq!(decode_coefficients(&encode_coefficients(&c)), Some(c));
        assert_eq!(decode_coefficients(&[0; 15]), None);
        assert_eq!(serial_number_u32(""), 0x811C_9DC5);
        assert_eq!(serial_number_u32("a"), 0xE40C_292C);
        assert_eq!(SAVE_SIGNATURE.to_le_bytes(), *b"save");
    }
}
