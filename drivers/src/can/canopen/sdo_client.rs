//! The SDO client side, sans-I/O: one upload or download transfer as a state machine.
//!
//! [`SdoTransfer::upload`] / [`SdoTransfer::download`] give the first request; each server
//! response goes to [`SdoTransfer::on_response`], which gives the next request, the result,
//! or the abort (with the abort frame the client owes the server, if any). Timing is the
//! caller's: a transfer without an answer is aborted with [`SdoAbort::TIMEOUT`].

use super::sdo::{SdoAbort, abort_frame};

/// What the next step of a transfer is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SdoStep {
    /// Send this request and wait for the next response.
    Send([u8; 8]),
    /// The transfer finished; for an upload, the value read (empty for a download).
    Done(Vec<u8>),
}

/// Why a transfer ended without success.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SdoFailure {
    /// The abort code.
    pub code: SdoAbort,
    /// Whether the server aborted (else the client did, for a bad response).
    pub by_server: bool,
    /// The abort frame the client must send the server (when the client aborts).
    pub send: Option<[u8; 8]>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Phase {
    InitiateUpload,
    Uploading { toggle: u8, size: Option<usize> },
    InitiateDownload,
    Downloading { toggle: u8, pos: usize, sent: usize },
    Finished,
}

/// One SDO transfer to or from `index`:`sub`.
#[derive(Debug, Clone)]
pub struct SdoTransfer {
    index: u16,
    sub: u8,
    phase: Phase,
    data: Vec<u8>,
}

impl SdoTransfer {
    /// Reads `index`:`sub`; returns the transfer and its first request.
    pub fn upload(index: u16, sub: u8) -> (Self, [u8; 8]) {
        let [lo, hi] = index.to_le_bytes();
        let transfer = Self {
            index,
            sub,
            phase: Phase::InitiateUpload,
            data: Vec::new(),
        };
        (transfer, [0x40, lo, hi, sub, 0, 0, 0, 0])
    }

    /// Writes `data` to `index`:`sub` (expedited up to 4 bytes, else segmented).
    pub fn download(index: u16, sub: u8, data: &[u8]) -> (Self, [u8; 8]) {
        let [lo, hi] = index.to_le_bytes();
        let mut first = [0x21, lo, hi, sub, 0, 0, 0, 0];
        if (1..=4).contains(&data.len()) {
            first[0] = 0x23 | ((4 - data.len() as u8) << 2);
            first[4..4 + data.len()].copy_from_slice(data);
        } else {
            first[4..8].copy_from_slice(&(data.len() as u32).to_le_bytes());
        }
        let transfer = Self {
            index,
            sub,
            phase: Phase::InitiateDownload,
            data: data.to_vec(),
        };
        (transfer, first)
    }

    /// The object this transfer is about.
    pub fn object(&self) -> (u16, u8) {
        (self.index, self.sub)
    }

    /// The abort to send when the server does not answer in time.
    pub fn timed_out(&mut self) -> SdoFailure {
        self.phase = Phase::Finished;
        self.client_abort(SdoAbort::TIMEOUT)
    }

    fn client_abort(&self, code: SdoAbort) -> SdoFailure {
        SdoFailure {
            code,
            by_server: false,
            send: Some(abort_frame(self.index, self.sub, code)),
        }
    }

    /// Handles one response's data bytes from the server.
    pub fn on_response(&mut self, response: &[u8]) -> Result<SdoStep, SdoFailure> {
        let Ok(r) = <[u8; 8]>::try_from(response) else {
            return Err(self.fail(SdoAbort::COMMAND_INVALID));
        };
        if r[0] == 0x80 {
            self.phase = Phase::Finished;
            let code = SdoAbort(u32::from_le_bytes([r[4], r[5], r[6], r[7]]));
            return Err(SdoFailure {
                code,
                by_server: true,
                send: None,
            });
        }
        let scs = r[0] >> 5;
        let same_object = u16::from_le_bytes([r[1], r[2]]) == self.index && r[3] == self.sub;
        match self.phase.clone() {
            Phase::InitiateUpload if scs == 2 && same_object => {
                if r[0] & 2 != 0 {
                    let n = if r[0] & 1 != 0 {
                        4 - usize::from((r[0] >> 2) & 3)
                    } else {
                        4
                    };
                    self.phase = Phase::Finished;
                    return Ok(SdoStep::Done(r[4..4 + n].to_vec()));
                }
                let size =
                    (r[0] & 1 != 0).then(|| u32::from_le_bytes([r[4], r[5], r[6], r[7]]) as usize);
                self.phase = Phase::Uploading { toggle: 0, size };
                Ok(SdoStep::Send([0x60, 0, 0, 0, 0, 0, 0, 0]))
            }
            Phase::Uploading { toggle, size } if scs == 0 => {
                if (r[0] >> 4) & 1 != toggle {
                    return Err(self.fail(SdoAbort::TOGGLE_NOT_ALTERNATED));
                }
                let n = 7 - usize::from((r[0] >> 1) & 7);
                self.data.extend_from_slice(&r[1..=n]);
                if self.data.len() > super::sdo::MAX_TRANSFER_LEN {
                    return Err(self.fail(SdoAbort::LENGTH_MISMATCH));
                }
                if r[0] & 1 == 0 {
                    let next = toggle ^ 1;
                    self.phase = Phase::Uploading { toggle: next, size };
                    return Ok(SdoStep::Send([0x60 | next << 4, 0, 0, 0, 0, 0, 0, 0]));
                }
                if size.is_some_and(|s| s != self.data.len()) {
                    return Err(self.fail(SdoAbort::LENGTH_MISMATCH));
                }
                self.phase = Phase::Finished;
                Ok(SdoStep::Done(std::mem::take(&mut self.data)))
            }
            Phase::InitiateDownload if scs == 3 && same_object => {
                if (1..=4).contains(&self.data.len()) {
                    self.phase = Phase::Finished;
                    return Ok(SdoStep::Done(Vec::new()));
                }
                Ok(self.next_segment(0, 0))
            }
            Phase::Downloading { toggle, pos, sent } if scs == 1 => {
                if (r[0] >> 4) & 1 != toggle {
                    return Err(self.fail(SdoAbort::TOGGLE_NOT_ALTERNATED));
                }
                let pos = pos + sent;
                if pos >= self.data.len() {
                    self.phase = Phase::Finished;
                    return Ok(SdoStep::Done(Vec::new()));
                }
                Ok(self.next_segment(toggle ^ 1, pos))
            }
            _ => Err(self.fail(SdoAbort::COMMAND_INVALID)),
        }
    }

    fn next_segment(&mut self, toggle: u8, pos: usize) -> SdoStep {
        let rest = &self.data[pos..];
        let n = rest.len().min(7);
        let last = u8::from(n == rest.len());
        let mut f = [0u8; 8];
        f[0] = toggle << 4 | ((7 - n as u8) << 1) | last;
        f[1..=n].copy_from_slice(&rest[..n]);
        self.phase = Phase::Downloading {
            toggle,
            pos,
            sent: n,
        };
        SdoStep::Send(f)
    }

    fn fail(&mut self, code: SdoAbort) -> SdoFailure {
        self.phase = Phase::Finished;
        self.client_abort(code)
    }
}
