//! The Rerun side of `fly`, `replay` and `refly`: the live view (`--rerun-connect`,
//! `--rerun-serve`) and the timeline written beside a run (`--rerun`). A build without the
//! `rerun` feature takes the same options and refuses them in one line (`backend`).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{Result, bail};
use flightlog::metadata::FlightMetadata;
use serde_json::Value;

pub use backend::{LiveSummary, LiveTarget, LiveView};

use crate::shared::terminal::escape;

/// Refuses `--rerun` before the run starts in a build without the Rerun SDK.
pub fn check_timeline(asked: bool) -> Result<()> {
    if asked {
        backend::check_timeline()?;
    }
    Ok(())
}

/// Writes `FLIGHT.rrd` beside a flight just written (`cbl fly --rerun`).
pub fn write_timeline_beside(flight: &Path) -> Result<PathBuf> {
    backend::write_beside(flight)
}

/// Writes `OUTPUT.rrd` beside a replay's output with its source overlaid, the source first
/// (`cbl replay --rerun`).
pub fn write_timeline_overlay(output: &Path, source: &Path) -> Result<PathBuf> {
    backend::write_overlay(output, source)
}

/// The live view and timeline through the Rerun SDK (the timeline crate).
#[cfg(feature = "rerun")]
mod backend {
    use std::path::{Path, PathBuf};
    use std::sync::{Arc, Mutex};
    use std::time::Duration;

    use anyhow::Result;
    use flightlog::metadata::FlightMetadata;
    use serde_json::{Value, json};
    use timeline::{LiveOptions, run_label};
    pub use timeline::{LiveSummary, LiveTarget, LiveView};

    use crate::shared::terminal::{errln, escape};

    pub fn write_beside(flight: &Path) -> Result<PathBuf> {
        Ok(timeline::write_beside(flight)?)
    }

    pub fn write_overlay(output: &Path, source: &Path) -> Result<PathBuf> {
        Ok(timeline::write_overlay(output, source)?)
    }

    pub fn start(target: LiveTarget, output: &Path, metadata: &FlightMetadata) -> Result<LiveView> {
        let view = LiveView::start(LiveOptions::new(
            target,
            &run_label(output),
            metadata.clone(),
        ))?;
        errln!("cbl: live view: {}", escape(view.url()));
        Ok(view)
    }

    pub fn finish(view: LiveView) -> LiveSummary {
        let summary = view.finish(Duration::from_secs(5));
        errln!(
            "cbl: live view: {} messages streamed, {} dropped for the viewer ({} frames), {} failure windows marked; {}",
            summary.sent,
            summary.dropped,
            summary.images_dropped,
            summary.failures,
            escape(&summary.viewer)
        );
        summary
    }

    pub fn to_json(s: &LiveSummary) -> Value {
        json!({
            "url": s.url,
            "sent": s.sent,
            "dropped": s.dropped,
            "images_dropped": s.images_dropped,
            "failures": s.failures,
            "viewer": s.viewer,
        })
    }

    pub fn check_connect(_url: &str) -> Result<()> {
        Ok(())
    }

    pub fn check_timeline() -> Result<()> {
        Ok(())
    }

    pub fn check_live(_target: &LiveTarget) -> Result<()> {
        Ok(())
    }

    /// A live view of each replay output, started before its first message; the view is kept
    /// in `slot` for [`super::LiveRun::finish`].
    pub fn watch(url: String, slot: Arc<Mutex<Option<LiveView>>>) -> replay::Watch {
        replay::Watch::new(move |output: &Path, metadata: &FlightMetadata| {
            let mut options = LiveOptions::new(
                LiveTarget::Connect(url.clone()),
                &run_label(output),
                metadata.clone(),
            );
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
}

/// A build without the Rerun SDK: the same options, each refused in one line. No value of the
/// view's types is ever made.
#[cfg(not(feature = "rerun"))]
mod backend {
    use std::path::{Path, PathBuf};
    use std::sync::{Arc, Mutex};

    use anyhow::{Result, bail};
    use flightlog::metadata::FlightMetadata;
    use serde_json::Value;

    /// Why: the feature, and the build that has it.
    const NO_RERUN: &str = "this cbl is built without the `rerun` feature (cargo build \
                            --release --no-default-features); `cargo build --release` builds \
                            it with the Rerun SDK";

    /// Where a live view would go (as the timeline crate has it).
    pub enum LiveTarget {
        Connect(String),
        Serve { bind: String, port: u16 },
    }

    /// A live view: none in this build.
    pub enum LiveView {}

    /// A live view's summary: none in this build.
    pub enum LiveSummary {}

    /// The tap of a live view (which this build never has).
    pub struct NoTap;

    impl recorder::FlightTap for NoTap {}

    impl LiveView {
        pub fn tap(&self) -> NoTap {
            match *self {}
        }
    }

    pub fn write_beside(flight: &Path) -> Result<PathBuf> {
        bail!("--rerun: {NO_RERUN} ({} is written)", flight.display())
    }

    pub fn write_overlay(output: &Path, _source: &Path) -> Result<PathBuf> {
        bail!("--rerun: {NO_RERUN} ({} is written)", output.display())
    }

    /// The one line refusing a live view.
    fn refusal(target: &LiveTarget) -> anyhow::Error {
        let option = match target {
            LiveTarget::Connect(_) => "--rerun-connect",
            LiveTarget::Serve { .. } => "--rerun-serve",
        };
        anyhow::anyhow!("{option}: {NO_RERUN}")
    }

    pub fn check_live(target: &LiveTarget) -> Result<()> {
        Err(refusal(target))
    }

    pub fn start(target: LiveTarget, _output: &Path, _: &FlightMetadata) -> Result<LiveView> {
        Err(refusal(&target))
    }

    pub fn finish(view: LiveView) -> LiveSummary {
        match view {}
    }

    pub fn to_json(summary: &LiveSummary) -> Value {
        match *summary {}
    }

    pub fn check_connect(_url: &str) -> Result<()> {
        bail!("--rerun-connect: {NO_RERUN}")
    }

    pub fn check_timeline() -> Result<()> {
        bail!("--rerun: {NO_RERUN}")
    }

    pub fn watch(_url: String, _slot: Arc<Mutex<Option<LiveView>>>) -> replay::Watch {
        replay::Watch::default()
    }
}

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

    /// Checks the options before the run starts: the address, and that this build has the
    /// Rerun SDK when a live view is asked for.
    pub fn check(&self) -> Result<()> {
        if let Some(target) = self.target()? {
            backend::check_live(&target)?;
        }
        Ok(())
    }

    /// Starts the live view of the run written to `output`, when asked for; its tap goes on
    /// the run's sink ([`recorder::TappedSink`]).
    pub fn start(&self, output: &Path, metadata: &FlightMetadata) -> Result<Option<LiveView>> {
        let Some(target) = self.target()? else {
            return Ok(None);
        };
        Ok(Some(backend::start(target, output, metadata)?))
    }
}

/// Waits for the live view to send what it has (at most 5 s more for the viewer), says what
/// it sent on stderr and returns it for `--json`.
pub fn finish(view: Option<LiveView>) -> Option<LiveSummary> {
    view.map(backend::finish)
}

/// The live view's summary as JSON (`null` without one).
pub fn to_json(summary: &Option<LiveSummary>) -> Value {
    summary.as_ref().map_or(Value::Null, backend::to_json)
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
    view: Arc<Mutex<Option<LiveView>>>,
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
        if let Some(url) = &url {
            backend::check_connect(url)?;
        }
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
        match self.url.clone() {
            None => replay::Watch::default(),
            Some(url) => backend::watch(url, self.view.clone()),
        }
    }

    /// After the run: waits for its live view and says what it sent (see [`finish`]).
    pub fn finish(&self) -> Option<LiveSummary> {
        let view = self.view.lock().ok().and_then(|mut slot| slot.take());
        finish(view)
    }
}
