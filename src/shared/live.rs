//! The live Rerun view of `fly`, `replay` and `refly` (`--rerun-connect`, `--rerun-serve`).

use std::path::Path;
use std::time::Duration;

use anyhow::{Result, bail};
use flightlog::metadata::FlightMetadata;
use serde_json::{Value, json};
use timeline::{LiveOptions, LiveSummary, LiveTarget, LiveView};

use crate::shared::terminal::{errln, escape};

/// Streaming the run to a Rerun viewer while it runs.
#[derive(clap::Args, Clone, Default)]
#[command(next_help_heading = "Live view (Rerun)")]
pub struct LiveArgs {
    /// Stream to a running Rerun viewer while flying (`rerun` started with no arguments
    /// listens on rerun+http://127.0.0.1:9876/proxy): the camera with the CBL, θ, d, the
    /// command, latency, events and failure windows as they happen. The loop never waits for
    /// it: what the viewer cannot take in time is dropped for the viewer only and counted;
    /// the flight file is the same with or without it.
    #[arg(long, value_name = "URL", conflicts_with = "rerun_serve")]
    pub rerun_connect: Option<String>,
    /// Host the gRPC server a Rerun viewer connects to (`rerun --connect
    /// rerun+http://ADDR/proxy`), at ADDR (default 127.0.0.1:9876; port 0 picks a free one).
    /// It keeps up to 512 MiB for a viewer that connects late, and closes when the command
    /// ends.
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = "127.0.0.1:9876"
    )]
    pub rerun_serve: Option<String>,
}

impl LiveArgs {
    /// The target asked for, if any.
    pub fn target(&self) -> Result<Option<LiveTarget>> {
        if let Some(url) = &self.rerun_connect {
            if !url.ends_with("/proxy") {
                bail!(
                    "--rerun-connect {}: a Rerun gRPC URL ends in /proxy, e.g. rerun+http://127.0.0.1:9876/proxy",
                    escape(url)
                );
            }
            return Ok(Some(LiveTarget::Connect(url.clone())));
        }
        let Some(addr) = &self.rerun_serve else {
            return Ok(None);
        };
        let Some((bind, port)) = addr.rsplit_once(':') else {
            bail!(
                "--rerun-serve {}: give HOST:PORT, e.g. 127.0.0.1:9876",
                escape(addr)
            );
        };
        let bind = bind.trim_start_matches('[').trim_end_matches(']');
        let Ok(port) = port.parse::<u16>() else {
            bail!(
                "--rerun-serve {}: the port is not a number in 0..=65535",
                escape(addr)
            );
        };
        Ok(Some(LiveTarget::Serve {
            bind: bind.to_string(),
            port,
        }))
    }

    /// Starts the live view of the run written to `output`, when asked for; its tap goes on
    /// the run's sink ([`recorder::TappedSink`]).
    pub fn start(&self, output: &Path, metadata: &FlightMetadata) -> Result<Option<LiveView>> {
        let Some(target) = self.target()? else {
            return Ok(None);
        };
        let label = timeline::run_label(output);
        let view = LiveView::start(LiveOptions::new(target, &label, metadata.clone()))?;
        errln!("cbl: live view: {}", escape(view.url()));
        Ok(Some(view))
    }
}

/// Waits for the live view to send what it has (at most 5 s more for the viewer), says what
/// it sent on stderr and returns it for `--json`.
pub fn finish(view: Option<LiveView>) -> Option<LiveSummary> {
    let summary = view?.finish(Duration::from_secs(5));
    errln!(
        "cbl: live view: {} messages streamed, {} dropped for the viewer ({} frames), {} failure windows marked; {}",
        summary.sent,
        summary.dropped,
        summary.images_dropped,
        summary.failures,
        escape(&summary.viewer)
    );
    Some(summary)
}

/// The live view's summary as JSON (`null` without one).
pub fn to_json(summary: &Option<LiveSummary>) -> Value {
    match summary {
        None => Value::Null,
        Some(s) => json!({
            "url": s.url,
            "sent": s.sent,
            "dropped": s.dropped,
            "images_dropped": s.images_dropped,
            "failures": s.failures,
            "viewer": s.viewer,
        }),
    }
}

/// Streaming a replay or re-fly to a Rerun viewer as it runs.
#[derive(clap::Args, Clone, Default)]
#[command(next_help_heading = "Live view (Rerun)")]
pub struct ConnectArgs {
    /// Stream each output to a running Rerun viewer as it is written
    /// (rerun+http://HOST:PORT/proxy; `rerun` with no arguments listens on
    /// rerun+http://127.0.0.1:9876/proxy), one recording per output, named by its file. The
    /// run waits for a viewer that keeps up (up to a second at a time; after that it drops for
    /// the viewer, counted). The output is the same with or without it.
    #[arg(long, value_name = "URL")]
    pub rerun_connect: Option<String>,
}

/// The live view of one replay or re-fly, started when the run knows its output's metadata.
#[derive(Clone, Default)]
pub struct LiveRun {
    url: Option<String>,
    view: std::sync::Arc<std::sync::Mutex<Option<LiveView>>>,
}

impl ConnectArgs {
    /// Checks the URL; the live view of each run is made by [`LiveRun::watch`].
    pub fn live_run(&self) -> Result<LiveRun> {
        let url = LiveArgs {
            rerun_connect: self.rerun_connect.clone(),
            rerun_serve: None,
        }
        .target()?
        .map(|_| self.rerun_connect.clone().unwrap_or_default());
        Ok(LiveRun {
            url,
            view: Default::default(),
        })
    }
}

impl LiveRun {
    /// A fresh slot for one run (the URL kept).
    pub fn for_run(&self) -> LiveRun {
        LiveRun {
            url: self.url.clone(),
            view: Default::default(),
        }
    }

    /// What the replay is given: a live view of its output, started before its first message.
    pub fn watch(&self) -> replay::Watch {
        let Some(url) = self.url.clone() else {
            return replay::Watch::default();
        };
        let slot = self.view.clone();
        replay::Watch::new(move |output: &Path, metadata: &FlightMetadata| {
            let label = timeline::run_label(output);
            let mut options =
                LiveOptions::new(LiveTarget::Connect(url.clone()), &label, metadata.clone());
            // A replay keeps no clock: it waits (up to a second) for a viewer that keeps up.
            options.wait_for_viewer = Some(Duration::from_secs(1));
            match LiveView::start(options) {
                Ok(view) => {
                    let tap: Box<dyn recorder::FlightTap> = Box::new(view.tap());
                    if let Ok(mut slot) = slot.lock() {
                        *slot = Some(view);
                    }
                    vec![tap]
                }
                Err(e) => {
                    errln!(
                        "cbl: live view of {}: {}",
                        output.display(),
                        escape(&e.to_string())
                    );
                    Vec::new()
                }
            }
        })
    }

    /// After the run: waits for its live view and says what it sent (see [`finish`]).
    pub fn finish(&self) -> Option<LiveSummary> {
        let view = self.view.lock().ok().and_then(|mut slot| slot.take());
        finish(view)
    }
}
