//! Checking a board's answer against the request it answers, shared by every [`crate::Board`].

use crate::board::{ChannelCoefficients, Identity};
use crate::protocol::{Request, Response, msg};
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

fn refused(request: &Request, response: &Response, board: &str) -> Error {
    let name = request_name(request.message_type());
    match response {
        Response::Nack { code, .. } => {
            Error::new(ErrorKind::Nack, format!("{board} refused {name}: {code:?}"))
        }
        other => Error::new(
            ErrorKind::Protocol,
            format!("{board} answered {name} with {other:?}"),
        ),
    }
}

/// An ACK, or the error the answer stands for.
pub fn expect_ack(request: &Request, response: Response, board: &str) -> Result<()> {
    match response {
        Response::Ack { .. } => Ok(()),
        other => Err(refused(request, &other, board)),
    }
}

/// An IDENTITY, or the error the answer stands for.
pub fn expect_identity(request: &Request, response: Response, board: &str) -> Result<Identity> {
    match response {
        Response::Identity(identity) => Ok(identity),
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
