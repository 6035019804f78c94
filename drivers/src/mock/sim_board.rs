//! [`SimBoard`]: the simulated block as a [`Board`] directly, with no bytes in between.
//!
//! The fastest way to run a procedure on the simulation (Monte Carlo tests). It runs the same
//! [`SimDevice`] as the byte-stream firmware, so only the framing is skipped; the protocol
//! path is exercised by [`super::in_process`] and [`super::PtyBoardServer`].

use async_trait::async_trait;

use super::device::{Reply, SimDevice};
use crate::answer::{
    expect_ack, expect_coefficients, expect_identity, expect_model_data, expect_model_status,
};
use crate::board::{
    Board, ChannelCoefficients, CompensatedSample, Identity, InputSource, ModelStatus, OutputMode,
    Sample,
};
use crate::protocol::{Request, Response};
use crate::{Error, ErrorKind, Result};

/// The simulated block reached without a transport.
#[derive(Debug)]
pub struct SimBoard {
    device: SimDevice,
}

impl SimBoard {
    /// A board running `device`.
    pub fn new(device: SimDevice) -> Self {
        Self { device }
    }

    /// The device behind the board (truth, NVM).
    pub fn device(&self) -> &SimDevice {
        &self.device
    }

    /// The device, to power-cycle it or change its state.
    pub fn device_mut(&mut self) -> &mut SimDevice {
        &mut self.device
    }

    /// Up to `max` (at least one) stream frames from `next`; a stream that ends is a timeout,
    /// an unplugged block a disconnection.
    fn drain<T>(
        &mut self,
        out: &mut Vec<T>,
        max: usize,
        next: fn(&mut SimDevice) -> Option<T>,
        what: &str,
    ) -> Result<()> {
        for _ in 0..max.max(1) {
            match next(&mut self.device) {
                Some(frame) => out.push(frame),
                None if self.device.is_unplugged() => {
                    return Err(Error::new(
                        ErrorKind::Disconnected,
                        "mock:direct was unplugged",
                    ));
                }
                None => {
                    return Err(Error::new(
                        ErrorKind::Timeout,
                        format!("mock:direct sends no {what}"),
                    ));
                }
            }
        }
        Ok(())
    }

    async fn ack(&mut self, request: Request) -> Result<()> {
        let response = self.exchange(&request)?;
        expect_ack(&request, response, "mock:direct")
    }

    fn exchange(&mut self, request: &Request) -> Result<Response> {
        if self.device.is_unplugged() {
            return Err(Error::new(
                ErrorKind::Disconnected,
                "mock:direct was unplugged",
            ));
        }
        match self.device.handle(request.clone()) {
            Reply::Send(response) => Ok(response),
            Reply::Nothing => Err(Error::new(
                ErrorKind::Timeout,
                format!("mock:direct did not answer {:?}", request.message_type()),
            )),
        }
    }
}

#[async_trait]
impl Board for SimBoard {
    async fn identify(&mut self) -> Result<Identity> {
        let request = Request::Identify;
        let response = self.exchange(&request)?;
        expect_identity(&request, response, "mock:direct")
    }

    async fn configure(&mut self, sample_rate_hz: u32, channel_mask: u32) -> Result<()> {
        let request = Request::Configure {
            sample_rate_hz,
            channel_mask,
        };
        let response = self.exchange(&request)?;
        expect_ack(&request, response, "mock:direct")
    }

    async fn set_input(&mut self, channel_mask: u32, input: InputSource) -> Result<()> {
        let request = Request::SetInput {
            channel_mask,
            input,
        };
        let response = self.exchange(&request)?;
        expect_ack(&request, response, "mock:direct")
    }

    async fn start_stream(&mut self) -> Result<()> {
        let request = Request::StartStream;
        let response = self.exchange(&request)?;
        expect_ack(&request, response, "mock:direct")
    }

    async fn stop_stream(&mut self) -> Result<()> {
        let request = Request::StopStream;
        let response = self.exchange(&request)?;
        expect_ack(&request, response, "mock:direct")
    }

    async fn read_samples(&mut self, out: &mut Vec<Sample>, max: usize) -> Result<()> {
        self.drain(out, max, SimDevice::next_sample, "samples")
    }

    async fn write_coefficients(&mut self, coefficients: &[ChannelCoefficients]) -> Result<()> {
        let request = Request::WriteCoefficients(coefficients.to_vec());
        let response = self.exchange(&request)?;
        expect_ack(&request, response, "mock:direct")
    }

    async fn read_coefficients(&mut self) -> Result<Vec<ChannelCoefficients>> {
        let request = Request::ReadCoefficients;
        let response = self.exchange(&request)?;
        expect_coefficients(&request, response, "mock:direct")
    }

    async fn model_status(&mut self) -> Result<ModelStatus> {
        let request = Request::ModelStatus;
        let response = self.exchange(&request)?;
        expect_model_status(&request, response, "mock:direct")
    }

    async fn write_model_chunk(&mut self, slot: u8, offset: u32, data: &[u8]) -> Result<()> {
        self.ack(Request::WriteModel {
            slot,
            offset,
            data: data.to_vec(),
        })
        .await
    }

    async fn read_model_chunk(&mut self, slot: u8, offset: u32, len: u16) -> Result<Vec<u8>> {
        let request = Request::ReadModel { slot, offset, len };
        let response = self.exchange(&request)?;
        expect_model_data(&request, response, "mock:direct")
    }

    async fn activate_model(&mut self, slot: u8, image_len: u32, image_crc: u32) -> Result<()> {
        self.ack(Request::ActivateModel {
            slot,
            image_len,
            image_crc,
        })
        .await
    }

    async fn set_output(&mut self, mode: OutputMode) -> Result<()> {
        self.ack(Request::SetOutput(mode)).await
    }

    async fn read_compensated(
        &mut self,
        out: &mut Vec<CompensatedSample>,
        max: usize,
    ) -> Result<()> {
        self.drain(out, max, SimDevice::next_compensated, "COMPENSATED frames")
    }

    fn describe(&self) -> String {
        format!("mock:direct ({})", self.device.spec().serial)
    }
}
