//! Checking a board's answer against the request it answers, shared by every [`crate::Board`].

use crate::board::{ChannelCoefficients, Identity};
use crate::protocol::{PROTOCOL_VERSION, Request, Response, SUPPORTED_VERSIONS, msg};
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
        msg::MODEL_STATUS => "MODEL_STATUS",
        msg::WRITE_MODEL => "WRITE_MODEL",
        msg::READ_MODEL => "READ_MODEL",
        msg::ACTIVATE_MODEL => "ACTIVATE_MODEL",
        msg::SET_OUTPUT => "SET_OUTPUT",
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
        msg::MODEL_SLOTS => "MODEL_SLOTS".to_owned(),
        msg::MODEL_DATA => "MODEL_DATA".to_owned(),
        msg::COMPENSATED => "COMPENSATED".to_owned(),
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
        Response::ModelSlots(_) => kind == msg::MODEL_STATUS,
        Response::ModelData { .. } => kind == msg::READ_MODEL,
        Response::Samples(_) | Response::Compensated(_) => false,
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
        Response::ModelSlots(_) => "MODEL_SLOTS".to_owned(),
        Response::ModelData { data, .. } => format!("MODEL_DATA ({} bytes)", data.len()),
        Response::Compensated(_) => "COMPENSATED".to_owned(),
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

/// Refuses a board whose IDENTITY names a protocol version outside
/// [`SUPPORTED_VERSIONS`]: `docs/protocol.md` §4.2 forbids talking to it beyond IDENTIFY.
pub fn check_protocol_version(identity: &Identity, board: &str) -> Result<()> {
    if SUPPORTED_VERSIONS.contains(&identity.protocol_version) {
        return Ok(());
    }
    Err(Error::new(
        ErrorKind::Protocol,
        format!(
            "{board} speaks protocol version {}; this station speaks versions 1 and \
             {PROTOCOL_VERSION} only",
            identity.protocol_version
        ),
    ))
}

/// A MODEL_SLOTS, or the error the answer stands for.
pub fn expect_model_status(
    request: &Request,
    response: Response,
    board: &str,
) -> Result<crate::board::ModelStatus> {
    match response {
        Response::ModelSlots(status) => Ok(status),
        other => Err(refused(request, &other, board)),
    }
}

/// A MODEL_DATA for the slot and offset asked, or the error the answer stands for.
pub fn expect_model_data(request: &Request, response: Response, board: &str) -> Result<Vec<u8>> {
    match (request, response) {
        (
            Request::ReadModel { slot, offset, len },
            Response::ModelData {
                slot: s,
                offset: o,
                data,
            },
        ) => {
            if s != *slot || o != *offset || data.len() > usize::from(*len) {
                return Err(Error::new(
                    ErrorKind::Protocol,
                    format!(
                        "{board} answered READ_MODEL slot {slot} offset {offset} len {len} with \
                         slot {s} offset {o}, {} bytes",
                        data.len()
                    ),
                ));
            }
            Ok(data)
        }
        (request, other) => Err(refused(request, &other, board)),
    }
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
