//! Frame layer: COBS(payload ‖ crc16_le) ‖ 0x00.

/// Largest payload (message type + body) accepted, in bytes.
pub const MAX_PAYLOAD_LEN: usize = 1024;

/// Counters of the frame layer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Frames with valid COBS and CRC.
    pub frames_ok: u64,
    /// Frames with valid COBS whose CRC did not match.
    pub crc_errors: u64,
    /// Frames with invalid COBS, or too short to hold a CRC (empty frames between two 0x00 are ignored, not counted).
    pub framing_errors: u64,
    /// Frames longer than the maximum, dropped up to the next 0x00.
    pub oversize_frames: u64,
}

/// Appends the wire form of `payload` to `out`.
pub fn encode_frame(payload: &[u8], out: &mut Vec<u8>) {
    let _ = (payload, out);
    todo!("helper B")
}

/// Incremental frame decoder; resynchronizes on the next 0x00 after any bad frame.
#[derive(Debug)]
pub struct FrameDecoder {
    _todo: (),
}

impl FrameDecoder {
    /// A decoder accepting payloads up to `max_payload_len` bytes.
    pub fn new(max_payload_len: usize) -> Self {
        let _ = max_payload_len;
        todo!("helper B")
    }
    /// Feeds bytes; calls `on_payload` with each good payload (type + body, CRC stripped).
    pub fn push(&mut self, bytes: &[u8], on_payload: &mut dyn FnMut(&[u8])) {
        let _ = (bytes, on_payload);
        todo!("helper B")
    }
    /// Counters so far.
    pub fn stats(&self) -> FrameStats {
        todo!("helper B")
    }
}
