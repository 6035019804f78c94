//! Checking a board's answer against the request it answers, shared by every [`crate::Board`].

use crate::board::{ChannelCoefficients, Identity};
use crate::protocol::{PROTOCOL_VERSION, Request, Response, msg};
use crate::{Error, ErrorKind, Result};

/// Name of a request type, for messages.
pub fn request_name(message_type: u8) -> &'static str {
    match message_type {
        msg::IDENTIFY => "IDENTIFY",
        msg::CONFIGURE => "CONFIGURE",
        msg::SET_INPUT => "SET_INPUT",
        msg::START_STREAM => "START_STREAM",
        msg::STOP_STREAM => "STOP_STREAM",
        msg::WRITE_COEFFICIENTS => "WRITE_COEFFICIENTS",
        msg::READ_COEFFICIENTS => "READ_COEFFICIENTS",
        _ => "unknown request",
    }
}

/// Name of a response type, for messages.
pub fn response_type_name(message_type: u8) -> String {
    match message_type {
        msg::ACK => "ACK".to_owned(),
        msg::NACK => "NACK".to_owned(),
        msg::IDENTITY => "IDENTITY".to_owned(),
        msg::SAMPLES => "SAMPLES".to_owned(),
        msg::COEFFICIENTS => "COEFFICIENTS".to_owned(),
        other => format!("message of type 0x{other:02x}"),
    }
}

/// Whether `response` is the final answer to `request` (not a stray sample or a late reply).
pub fn answers(request: &Request, response: &Response) -> bool {
    let kind = request.message_type();
    match response {
        Response::Ack { request } | Response::Nack { request, .. } => *request == kind,
        Response::Identity(_) => kind == msg::IDENTIFY,
        Response::Coefficients(_) => kind == msg::READ_COEFFICIENTS,
        Response::Samples(_) => false,
    }
}

/// A response in words, for messages: `ACK of CONFIGURE`, `IDENTITY`, `SAMPLES`.
pub fn response_name(response: &Response) -> String {
    match response {
        Response::Ack { request } => format!("ACK of {}", request_name(*request)),
        Response::Nack { request, code } => format!("NACK of {}: {code}", request_name(*request)),
        Response::Identity(_) => "IDENTITY".to_owned(),
        Response::Samples(_) => "SAMPLES".to_owned(),
        Response::Coefficients(c) => format!("COEFFICIENTS ({} entries)", c.len()),
    }
}

fn refused(request: &Request, response: &Response, board: &str) -> Error {
    let name = request_name(request.message_type());
    match response {
        Response::Nack { code, .. } => {
            Error::new(ErrorKind::Nack, format!("{board} refused {name}: {code}"))
        }
        other => Error::new(
            ErrorKind::Protocol,
            format!("{board} answered {name} with {}", response_name(other)),
        ),
    }
}

/// Refuses a board whose IDENTITY names a protocol version other than
/// [`PROTOCOL_VERSION`]: `docs/protocol.md` §4.2 forbids talking to it beyond IDENTIFY.
pub fn check_protocol_version(identity: &Identity, board: &str) -> Result<()> {
    if identity.protocol_version == PROTOCOL_VERSION {
        return Ok(());
    }
    Err(Error::new(
        ErrorKind::Protocol,
        format!(
            "{board} speaks protocol version {}; this station speaks version {PROTOCOL_VERSION} only",
            identity.protocol_version
        ),
    ))
}

/// An ACK, or the error the answer stands for.
pub fn expect_ack(request: &Request, response: Response, board: &str) -> Result<()> {
    match response {
        Response::Ack { .. } => Ok(()),
        other => Err(refused(request, &other, board)),
    }
}

/// An IDENTITY of protocol version 1, or the error the answer stands for.
pub fn expect_identity(request: &Request, response: Response, board: &str) -> Result<Identity> {
    match response {
        Response::Identity(identity) => {
            check_protocol_version(&identity, board)?;
            Ok(identity)
        }
        other => Err(refused(request, &other, board)),
    }
}

/// A COEFFICIENTS, or the error the answer stands for.
pub fn expect_coefficients(
    request: &Request,
    response: Response,
    board: &str,
) -> Result<Vec<ChannelCoefficients>> {
    match response {
        Response::Coefficients(c) => Ok(c),
        other => Err(refused(request, &other, board)),
    }
}
