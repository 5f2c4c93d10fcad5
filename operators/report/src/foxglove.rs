//! `report/foxglove`: the graph, live in Foxglove (Open connection → Foxglove WebSocket).

use std::sync::Arc;

use foxglove::{Context as FoxgloveContext, WebSocketServer, WebSocketServerHandle};
use nighthawk_runtime::{Context, Event, Operator, OperatorError, PortDecl};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{info, info_span};

use nighthawk_foxglove::{self as channels, Channels, ImageEncoding};

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LiveParams {
    /// Address to listen on. Loopback by default: the server has no authentication, so reach
    /// it from elsewhere through an SSH tunnel rather than binding it wide.
    pub host: String,
    /// TCP port (0: any free one, logged at start).
    pub port: u16,
    /// Messages queued per client before the oldest are dropped: a slow client loses messages,
    /// the graph never waits for it.
    pub message_backlog_size: usize,
    /// raw (foxglove.RawImage) or png (foxglove.CompressedImage).
    pub image: ImageEncoding,
}

impl Default for LiveParams {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".to_owned(),
            port: 8765,
            message_backlog_size: 64,
            image: ImageEncoding::Raw,
        }
    }
}

pub struct FoxgloveLive {
    channels: Channels,
    server: Option<WebSocketServerHandle>,
    _context: Arc<FoxgloveContext>,
}

impl Operator for FoxgloveLive {
    const NAME: &'static str = "report/foxglove";
    const DOC: &'static str = "Live Foxglove view: a Foxglove WebSocket server (foxglove.sdk.v1) publishing frames, scores, optimiser state, setpoints, optimum, trigger events and robot commands.";
    const INPUTS: &'static [PortDecl] = channels::INPUTS;
    const OUTPUTS: &'static [PortDecl] = &[];
    type Params = LiveParams;

    fn new(params: LiveParams, _ctx: &mut Context) -> Result<Self, OperatorError> {
        if params.message_backlog_size == 0 {
            return Err(OperatorError::Config(
                "message_backlog_size must be ≥ 1 message".to_owned(),
            ));
        }
        let context = FoxgloveContext::new();
        let channels = Channels::new(&context, params.image)
            .map_err(|e| OperatorError::Config(e.to_string()))?;
        let server = WebSocketServer::new()
            .name("nighthawk")
            .bind(params.host.clone(), params.port)
            .message_backlog_size(params.message_backlog_size)
            .context(&context)
            .start_blocking()
            .map_err(|e| {
                OperatorError::Config(format!(
                    "cannot start the Foxglove server on {}:{}: {e} (is another graph serving there? set `port`)",
                    params.host, params.port
                ))
            })?;
        info!(
            url = %format!("ws://{}:{}", params.host, server.port()),
            "Foxglove server listening; open it in Foxglove with Open connection → Foxglove WebSocket"
        );
        Ok(Self {
            channels,
            server: Some(server),
            _context: context,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input { input, data } => {
                let _span = info_span!("foxglove", input).entered();
                self.channels
                    .log_input(input, data)
                    .map_err(|e| OperatorError::Failed(e.to_string()))
            }
            Event::Stop => {
                let counts = self.channels.counts();
                info!(
                    frames = counts.frames,
                    messages = counts.messages,
                    "Foxglove server stopping"
                );
                // Dropping the shutdown handle aborts the client tasks at once: a slow client
                // must not hold the graph's shutdown either.
                if let Some(server) = self.server.take() {
                    drop(server.stop());
                }
                Ok(())
            }
            Event::Timer => Ok(()),
        }
    }
}
