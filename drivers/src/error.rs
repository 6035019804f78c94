//! The driver error type: what went wrong talking to a board, rig or chamber, with a kind to branch on.

use std::fmt;

/// What kind of failure a driver [`Error`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The board did not answer in time.
    Timeout,
    /// The board answered NACK.
    Nack,
    /// The link is gone (port closed, board unplugged).
    Disconnected,
    /// The board said something that does not follow protocol v1.
    Protocol,
    /// Opening or configuring the transport failed.
    Io,
    /// A block description or argument is invalid.
    InvalidInput,
    /// The operator aborted (answered a rig prompt with 'a').
    Aborted,
    /// A temperature chamber reports an alarm (a station aborts on it); the message names
    /// the chamber and the alarm text.
    ChamberAlarm,
    /// A value outside a device's stated limits (a chamber setpoint or ramp), refused
    /// before it was sent; the message names the device, the value and the limits.
    OutOfRange,
}

/// A driver error: a kind plus a message naming what and where.
#[derive(Debug, Clone)]
pub struct Error {
    kind: ErrorKind,
    message: String,
}

/// Result alias for the driver crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Makes an error of `kind` with an operator-readable `message`.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
        }
    }

    /// The kind of failure.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    /// The message, without the kind.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// Whether retrying the same request may succeed (a timeout or a NACK for a busy board).
    pub fn is_retryable(&self) -> bool {
        matches!(self.kind, ErrorKind::Timeout)
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = match self.kind {
            ErrorKind::Timeout => "board timeout",
            ErrorKind::Nack => "board refused",
            ErrorKind::Disconnected => "board disconnected",
            ErrorKind::Protocol => "protocol error",
            ErrorKind::Io => "transport error",
            ErrorKind::InvalidInput => "invalid input",
            ErrorKind::Aborted => "aborted by the operator",
            ErrorKind::ChamberAlarm => "chamber alarm",
            ErrorKind::OutOfRange => "out of range",
        };
        write!(f, "{kind}: {}", self.message)
    }
}

impl std::error::Error for Error {}
