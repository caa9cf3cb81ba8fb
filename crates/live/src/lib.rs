//! The daemon's live view: the flight served over the Foxglove WebSocket protocol
//! (subprotocol `foxglove.sdk.v1`, the `foxglove` crate's server) while `heli run` flies, for
//! the Foxglove app (and anything else that speaks the protocol).
//!
//! The channels are the log's, defined once in [`heli_telemetry::channels`]: the same
//! topics, JSON schemas and message JSON as `heli log mcap` writes. [`LiveView::publish`] is
//! called by the daemon's logger thread with every entry it takes off the telemetry ring
//! (never by the control thread): ticks are published at the configured rate (by loop time,
//! so skipped periods do not bunch them), events all. Each client has a queue of its own in
//! the server; a client that reads too slowly loses the oldest messages of its queue, so a
//! stuck client costs itself messages, and the logger nothing but the JSON it formats.
//! Nothing is formatted for a channel that no client subscribes to.

#![deny(unsafe_code)]

use std::net::SocketAddr;
use std::sync::Arc;

use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};
use heli_telemetry::channels::{self, Channel, MESSAGE_ENCODING, SCHEMA_ENCODING};
use heli_telemetry::{Entry, EventRecord, TickRecord};

/// Messages a client's queue holds before the oldest are dropped (about 2 s of every channel
/// at 100 Hz).
pub const CLIENT_BACKLOG: usize = 2048;

/// How the live view is served.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveSettings {
    /// Where to listen (port 0: any free port; [`LiveView::port`] says which).
    pub address: SocketAddr,
    /// Ticks published per second on each tick channel, Hz.
    pub rate_hz: f64,
}

/// A running live view.
pub struct LiveView {
    /// The channels' context: the server holds it weakly, so it lives here.
    _context: Arc<Context>,
    server: Option<WebSocketServerHandle>,
    ticks: Vec<(Channel<TickRecord>, Arc<RawChannel>)>,
    events: Arc<RawChannel>,
    period_ns: u64,
    /// The loop time from which the next tick is published, ns.
    next_ns: u64,
    port: u16,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("port", &self.port)
            .field("period_ns", &self.period_ns)
            .finish_non_exhaustive()
    }
}

fn raw_channel<T: channels::Stamped>(
    context: &Arc<Context>,
    channel: &Channel<T>,
) -> Result<Arc<RawChannel>, String> {
    context
        .channel_builder(channel.topic)
        .message_encoding(MESSAGE_ENCODING)
        .schema(Schema::new(
            channel.schema_name,
            SCHEMA_ENCODING,
            channel.schema().into_bytes(),
        ))
        .build_raw()
        .map_err(|e| format!("cannot make the channel {}: {e}", channel.topic))
}

impl LiveView {
    /// Advertises the channels and starts the server (its own threads).
    ///
    /// # Errors
    /// The address cannot be listened on (in use, not this machine's), said with the address.
    pub fn start(settings: &LiveSettings) -> Result<Self, String> {
        let context = Context::new();
        let ticks = channels::TICK_CHANNELS
            .iter()
            .map(|c| raw_channel(&context, c).map(|raw| (*c, raw)))
            .collect::<Result<Vec<_>, _>>()?;
        let events = raw_channel(&context, &channels::EVENTS)?;
        let server = context
            .websocket_server()
            .name("heli")
            .bind(settings.address.ip().to_string(), settings.address.port())
            .message_backlog_size(CLIENT_BACKLOG)
            .start_blocking()
            .map_err(|e| format!("cannot serve the live view on {}: {e}", settings.address))?;
        let port = server.port();
        Ok(Self {
            _context: context,
            server: Some(server),
            ticks,
            events,
            period_ns: ((1e9 / settings.rate_hz.max(1e-3)).round() as u64).max(1),
            next_ns: 0,
            port,
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Publishes an entry: an event always, a tick when the rate's next time has come.
    pub fn publish(&mut self, entry: &Entry) {
        match entry {
            Entry::Tick(t) => {
                // On whole nanoseconds of loop time: one tick per period of the rate.
                let time_ns = channels::log_time_ns(t.time_s);
                if time_ns < self.next_ns {
                    return;
                }
                self.next_ns = (time_ns / self.period_ns + 1) * self.period_ns;
                let meta = PartialMetadata {
                    log_time: Some(time_ns),
                };
                for (channel, raw) in &self.ticks {
                    if raw.has_sinks()
                        && let Some(json) = channel.message(t)
                    {
                        raw.log_with_meta(json.as_bytes(), meta);
                    }
                }
            }
            Entry::Event(e) => {
                if !self.events.has_sinks() {
                    return;
                }
                let record = EventRecord {
                    tick: e.tick,
                    time_s: e.time_s,
                    kind: e.kind.name().to_owned(),
                    detail: e.detail.to_owned(),
                    value: e.value,
                };
                if let Some(json) = channels::EVENTS.message(&record) {
                    self.events.log_with_meta(
                        json.as_bytes(),
                        PartialMetadata {
                            log_time: Some(channels::log_time_ns(e.time_s)),
                        },
                    );
                }
            }
        }
    }
}

impl Drop for LiveView {
    /// Stops the server: no more connections or messages; each client's task ends on its own
    /// (it is not waited for: a client that never reads would hold its task, and with it the
    /// daemon's exit, forever).
    fn drop(&mut self) {
        if let Some(server) = self.server.take() {
            server.stop().detach_all();
        }
    }
}
