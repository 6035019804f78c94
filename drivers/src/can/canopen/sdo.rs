//! SDO (CiA 301 §7.2.4): expedited and segmented upload/download, server and client, sans-I/O.
//!
//! A client sends 8-byte requests on COB-ID 0x600 + node, the server answers on 0x580 +
//! node. Byte 0 is the command specifier; initiate frames carry the index (LE, bytes 1–2)
//! and sub-index (byte 3):
//!
//! ```text
//! download initiate  C→S 001x nn e s | idx | sub | data (e=1) or size u32 (s=1, e=0)
//!                    S→C 0110 0000   | idx | sub | 0
//! download segment   C→S 000t nnn c  | 7 data bytes (7−n valid; c=1 last)
//!                    S→C 001t 0000   | 0
//! upload initiate    C→S 0100 0000   | idx | sub | 0
//!                    S→C 010x nn e s | idx | sub | data or size
//! upload segment     C→S 011t 0000   | 0
//!                    S→C 000t nnn c  | 7 data bytes
//! abort              either 1000 0000 | idx | sub | abort code u32
//! ```
//!
//! The toggle bit t starts at 0 and alternates per segment; a repeated toggle aborts with
//! [`SdoAbort::TOGGLE_NOT_ALTERNATED`].

use std::fmt;

/// COB-ID base of SDO requests (client → server): 0x600 + node id.
pub const SDO_REQUEST_BASE: u16 = 0x600;
/// COB-ID base of SDO responses (server → client): 0x580 + node id.
pub const SDO_RESPONSE_BASE: u16 = 0x580;

/// An SDO abort code (CiA 301 Table 22).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SdoAbort(pub u32);

impl SdoAbort {
    /// 0x05030000 toggle bit not alternated.
    pub const TOGGLE_NOT_ALTERNATED: Self = Self(0x0503_0000);
    /// 0x05040000 SDO protocol timed out.
    pub const TIMEOUT: Self = Self(0x0504_0000);
    /// 0x05040001 client/server command specifier not valid or unknown.
    pub const COMMAND_INVALID: Self = Self(0x0504_0001);
    /// 0x06010001 attempt to read a write-only object.
    pub const WRITE_ONLY: Self = Self(0x0601_0001);
    /// 0x06010002 attempt to write a read-only object.
    pub const READ_ONLY: Self = Self(0x0601_0002);
    /// 0x06020000 object does not exist in the object dictionary.
    pub const OBJECT_DOES_NOT_EXIST: Self = Self(0x0602_0000);
    /// 0x06070010 data type does not match, length of service parameter does not match.
    pub const LENGTH_MISMATCH: Self = Self(0x0607_0010);
    /// 0x06090011 sub-index does not exist.
    pub const SUB_INDEX_DOES_NOT_EXIST: Self = Self(0x0609_0011);
    /// 0x06090030 invalid value for parameter (download only).
    pub const INVALID_VALUE: Self = Self(0x0609_0030);
    /// 0x08000000 general error.
    pub const GENERAL: Self = Self(0x0800_0000);
    /// 0x08000022 data cannot be transferred or stored because of the present device state.
    pub const DEVICE_STATE: Self = Self(0x0800_0022);
    /// 0x08000024 no data available (a v2 block with no valid model asked for compensated
    /// output).
    pub const NO_DATA: Self = Self(0x0800_0024);

    /// What the code means (CiA 301 wording).
    pub fn description(self) -> &'static str {
        match self.0 {
            0x0503_0000 => "toggle bit not alternated",
            0x0504_0000 => "SDO protocol timed out",
            0x0504_0001 => "command specifier not valid or unknown",
            0x0601_0001 => "attempt to read a write-only object",
            0x0601_0002 => "attempt to write a read-only object",
            0x0602_0000 => "object does not exist in the object dictionary",
            0x0607_0010 => "data type or length does not match",
            0x0609_0011 => "sub-index does not exist",
            0x0609_0030 => "invalid value for parameter",
            0x0800_0000 => "general error",
            0x0800_0022 => "not possible in the present device state",
            0x0800_0024 => "no data available",
            _ => "unlisted abort code",
        }
    }
}

impl fmt::Display for SdoAbort {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:08X} ({})", self.0, self.description())
    }
}

/// What an SDO server serves: reads and writes of (index, sub-index) as bytes.
pub trait ObjectAccess {
    /// The value of `index`:`sub`, little-endian as on the wire.
    fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, SdoAbort>;
    /// Stores `data` into `index`:`sub`.
    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort>;
}

/// An abort frame for `index`:`sub`.
pub fn abort_frame(index: u16, sub: u8, code: SdoAbort) -> [u8; 8] {
    let mut f = initiate(0x80, index, sub);
    f[4..8].copy_from_slice(&code.0.to_le_bytes());
    f
}

fn initiate(command: u8, index: u16, sub: u8) -> [u8; 8] {
    let [lo, hi] = index.to_le_bytes();
    [command, lo, hi, sub, 0, 0, 0, 0]
}

fn multiplexer(frame: &[u8; 8]) -> (u16, u8) {
    (u16::from_le_bytes([frame[1], frame[2]]), frame[3])
}

/// A data segment (`first` = command bits above the toggle) carrying up to 7 bytes of `rest`.
fn segment(command: u8, toggle: u8, rest: &[u8]) -> ([u8; 8], usize) {
    let n = rest.len().min(7);
    let last = u8::from(n == rest.len());
    let mut f = [0u8; 8];
    f[0] = command | toggle << 4 | ((7 - n as u8) << 1) | last;
    f[1..=n].copy_from_slice(&rest[..n]);
    (f, n)
}

fn as_frame(data: &[u8]) -> Option<[u8; 8]> {
    data.try_into().ok()
}

#[derive(Debug, Default)]
enum ServerState {
    #[default]
    Idle,
    Download {
        index: u16,
        sub: u8,
        toggle: u8,
        size: Option<usize>,
        buf: Vec<u8>,
    },
    Upload {
        index: u16,
        sub: u8,
        toggle: u8,
        data: Vec<u8>,
        pos: usize,
    },
}

/// Largest segmented download a server accepts, in bytes: a whole NVM image
/// (`crate::nvm::MAX_IMAGE_LEN`, through 0x2400:1).
pub const MAX_TRANSFER_LEN: usize = crate::nvm::MAX_IMAGE_LEN;

/// The server side of one SDO channel.
#[derive(Debug, Default)]
pub struct SdoServer {
    state: ServerState,
}

impl SdoServer {
    /// An idle server.
    pub fn new() -> Self {
        Self::default()
    }

    /// Handles one request's data bytes; the response to send, if any (none after an abort
    /// from the client).
    pub fn handle(&mut self, request: &[u8], od: &mut dyn ObjectAccess) -> Option<[u8; 8]> {
        let Some(req) = as_frame(request) else {
            self.state = ServerState::Idle;
            return Some(abort_frame(0, 0, SdoAbort::COMMAND_INVALID));
        };
        let (index, sub) = multiplexer(&req);
        let state = std::mem::take(&mut self.state);
        let reply = match (req[0] >> 5, state) {
            (4, _) => return None,
            (1, _) => self.initiate_download(&req, od),
            (2, _) => self.initiate_upload(index, sub, od),
            (
                0,
                ServerState::Download {
                    index,
                    sub,
                    toggle,
                    size,
                    mut buf,
                },
            ) => {
                let t = (req[0] >> 4) & 1;
                if t != toggle {
                    return Some(abort_frame(index, sub, SdoAbort::TOGGLE_NOT_ALTERNATED));
                }
                let n = 7 - usize::from((req[0] >> 1) & 7);
                buf.extend_from_slice(&req[1..=n]);
                if buf.len() > MAX_TRANSFER_LEN {
                    return Some(abort_frame(index, sub, SdoAbort::LENGTH_MISMATCH));
                }
                let reply = [0x20 | t << 4, 0, 0, 0, 0, 0, 0, 0];
                if req[0] & 1 == 0 {
                    self.state = ServerState::Download {
                        index,
                        sub,
                        toggle: t ^ 1,
                        size,
                        buf,
                    };
                    return Some(reply);
                }
                if size.is_some_and(|s| s != buf.len()) {
                    return Some(abort_frame(index, sub, SdoAbort::LENGTH_MISMATCH));
                }
                match od.write(index, sub, &buf) {
                    Ok(()) => reply,
                    Err(code) => abort_frame(index, sub, code),
                }
            }
            (
                3,
                ServerState::Upload {
                    index,
                    sub,
                    toggle,
                    data,
                    pos,
                },
            ) => {
                let t = (req[0] >> 4) & 1;
                if t != toggle {
                    return Some(abort_frame(index, sub, SdoAbort::TOGGLE_NOT_ALTERNATED));
                }
                let (reply, n) = segment(0x00, t, &data[pos..]);
                if pos + n < data.len() {
                    self.state = ServerState::Upload {
                        index,
                        sub,
                        toggle: t ^ 1,
                        data,
                        pos: pos + n,
                    };
                }
                reply
            }
            _ => abort_frame(index, sub, SdoAbort::COMMAND_INVALID),
        };
        Some(reply)
    }

    fn initiate_download(&mut self, req: &[u8; 8], od: &mut dyn ObjectAccess) -> [u8; 8] {
        let (index, sub) = multiplexer(req);
        let (expedited, sized) = (req[0] & 2 != 0, req[0] & 1 != 0);
        if expedited {
            let n = if sized {
                4 - usize::from((req[0] >> 2) & 3)
            } else {
                4
            };
            return match od.write(index, sub, &req[4..4 + n]) {
                Ok(()) => initiate(0x60, index, sub),
                Err(code) => abort_frame(index, sub, code),
            };
        }
        let size = sized.then(|| u32::from_le_bytes([req[4], req[5], req[6], req[7]]) as usize);
        if size.is_some_and(|s| s > MAX_TRANSFER_LEN) {
            return abort_frame(index, sub, SdoAbort::LENGTH_MISMATCH);
        }
        self.state = ServerState::Download {
            index,
            sub,
            toggle: 0,
            size,
            buf: Vec::new(),
        };
        initiate(0x60, index, sub)
    }

    fn initiate_upload(&mut self, index: u16, sub: u8, od: &mut dyn ObjectAccess) -> [u8; 8] {
        let data = match od.read(index, sub) {
            Ok(data) => data,
            Err(code) => return abort_frame(index, sub, code),
        };
        if (1..=4).contains(&data.len()) {
            let mut f = initiate(0x43 | ((4 - data.len() as u8) << 2), index, sub);
            f[4..4 + data.len()].copy_from_slice(&data);
            return f;
        }
        let mut f = initiate(0x41, index, sub);
        f[4..8].copy_from_slice(&(data.len() as u32).to_le_bytes());
        self.state = ServerState::Upload {
            index,
            sub,
            toggle: 0,
            data,
            pos: 0,
        };
        f
    }
}

#[cfg(test)]
#[path = "sdo_tests.rs"]
mod tests;
