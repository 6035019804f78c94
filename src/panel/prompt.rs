//! [`PanelRig`]: the operator prompt in the browser. Every rig command becomes a question on
//! the live run's card (the same words as the terminal's [`PromptRig`], a drawing of the
//! block) and waits for Continue, Repeat (ask again) or Abort from the page.
//!
//! It is raced against the terminal prompt when the server has one
//! ([`strapcal_drivers::rig::FirstAnswer`]): whichever answers first wins, and a question
//! answered elsewhere is withdrawn from the page.
//!
//! [`PromptRig`]: strapcal_drivers::rig::PromptRig

use std::sync::Arc;

use async_trait::async_trait;
use strapcal_drivers::rig::{Orientation, Question, RateCommand, Rig};
use strapcal_drivers::{Error, ErrorKind, Result};

use super::live::{Answer, LiveRun, PromptView};

/// The browser's operator prompt of one live run.
pub struct PanelRig {
    run: Arc<LiveRun>,
    orientation: Option<Orientation>,
}

impl PanelRig {
    /// Prompts on `run`'s card.
    pub fn new(run: Arc<LiveRun>) -> Self {
        Self {
            run,
            orientation: None,
        }
    }

    /// Asks until Continue or Abort (Repeat asks again).
    async fn confirm(
        &mut self,
        kind: &'static str,
        question: Question,
        orientation: Option<&Orientation>,
        rate: Option<&RateCommand>,
    ) -> Result<()> {
        loop {
            let prompt = PromptView {
                seq: 0,
                kind,
                instruction: question.instruction.clone(),
                condition: question.condition.clone(),
                c_block_from_ned: orientation.or(self.orientation.as_ref()).map(rows),
                rate: rate.map(|r| (r.axis.name().to_owned(), r.rate_rad_s.to_degrees())),
            };
            let (seq, answer) = self.run.ask(prompt);
            // Withdrawn from the page however this wait ends (answered, answered on the
            // terminal, run cancelled).
            let _withdraw = Withdraw(&self.run, seq);
            match answer.await {
                Ok(Answer::Continue) => return Ok(()),
                Ok(Answer::Repeat) => continue,
                Ok(Answer::Abort) => {
                    return Err(Error::new(
                        ErrorKind::Aborted,
                        format!("panel: operator aborted at: {}", question.condition),
                    ));
                }
                Err(_) => {
                    return Err(Error::new(
                        ErrorKind::Disconnected,
                        format!("panel: the question was dropped: {}", question.condition),
                    ));
                }
            }
        }
    }
}

struct Withdraw<'a>(&'a LiveRun, u64);

impl Drop for Withdraw<'_> {
    fn drop(&mut self) {
        self.0.withdraw(self.1);
    }
}

fn rows(o: &Orientation) -> [[f64; 3]; 3] {
    let m = o.c_block_from_ned();
    let m = m.matrix();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

#[async_trait]
impl Rig for PanelRig {
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()> {
        self.confirm(
            "position",
            Question::position(orientation),
            Some(orientation),
            None,
        )
        .await?;
        self.orientation = Some(*orientation);
        Ok(())
    }

    async fn set_rate(&mut self, command: &RateCommand) -> Result<()> {
        let question = Question::rate(command)?;
        self.confirm("rate", question, None, Some(command)).await
    }

    async fn stop(&mut self) -> Result<()> {
        let question = Question::stop(self.orientation.as_ref());
        self.confirm("stop", question, None, None).await
    }

    async fn wait_settled(&mut self) -> Result<()> {
        Ok(())
    }

    fn describe(&self) -> String {
        "prompt:panel".to_owned()
    }
}
