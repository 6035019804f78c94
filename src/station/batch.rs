//! Several boards at once: one task per board, each with its own run ([`calibrate_all`]).

use std::sync::Arc;

use strapcal_drivers::rig::Rig;

use super::boards::OpenedBoard;
use super::{Fixtures, Progress, RunContext, RunReport, calibrate_with};
use crate::config::Config;
use crate::storage::Store;

/// Calibrates several boards concurrently, one task per board, each with its own run.
///
/// `progress_for(i)` gives the progress sink of board `i`. Reports come back in board order.
pub async fn calibrate_all(
    boards: Vec<OpenedBoard>,
    config: &Config,
    store: &Store,
    run: &RunContext,
    progress_for: impl Fn(usize) -> Arc<dyn Progress>,
) -> anyhow::Result<Vec<(RunReport, Option<strapcal_drivers::mock::BlockSpec>)>> {
    let mut tasks = tokio::task::JoinSet::new();
    for (i, opened) in boards.into_iter().enumerate() {
        let (config, store, run, progress) =
            (config.clone(), store.clone(), run.clone(), progress_for(i));
        tasks.spawn(async move {
            let OpenedBoard {
                mut board,
                mut rig,
                mut chamber,
                truth,
                server,
            } = opened;
            let fixtures = Fixtures {
                rig: rig.as_deref_mut().map(|r| r as &mut dyn Rig),
                chamber: chamber
                    .as_deref_mut()
                    .map(|c| c as &mut dyn strapcal_drivers::chamber::Chamber),
            };
            let report = calibrate_with(
                board.as_mut(),
                fixtures,
                &config,
                &store,
                &run,
                progress.as_ref(),
            )
            .await;
            drop(chamber);
            drop(rig);
            drop(board);
            drop(server);
            (i, report.map(|r| (r, truth)))
        });
    }
    let mut reports = Vec::new();
    while let Some(joined) = tasks.join_next().await {
        let (i, report) = joined?;
        reports.push((i, report?));
    }
    reports.sort_by_key(|(i, _)| *i);
    Ok(reports.into_iter().map(|(_, r)| r).collect())
}
