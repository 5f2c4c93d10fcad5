//! The operator API: what an operator implements ([`Operator`], its ports) and what it sees of
//! the runtime ([`Context`], [`Event`]). The node engine and the registry use this module; it
//! uses neither.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use nighthawk_messages::*;
use nighthawk_messages::{FrameHeader, Message, MessageKind, WireMessage};
use schemars::JsonSchema;
use serde::de::DeserializeOwned;

use crate::error::OperatorError;
use crate::ports::{FrameOutput, FrameSample, Output};

/// One input or output an operator declares.
#[derive(Debug, Clone, Copy)]
pub struct PortDecl {
    pub name: &'static str,
    pub kind: MessageKind,
    /// Inputs only: the graph must wire it.
    pub required: bool,
    pub doc: &'static str,
}

impl PortDecl {
    pub const fn required(name: &'static str, kind: MessageKind, doc: &'static str) -> Self {
        Self {
            name,
            kind,
            required: true,
            doc,
        }
    }

    pub const fn optional(name: &'static str, kind: MessageKind, doc: &'static str) -> Self {
        Self {
            name,
            kind,
            required: false,
            doc,
        }
    }
}

/// A dataflow operator: a loop over typed input events.
///
/// `Params` is deserialised from the node's `params:` with unknown keys rejected; its doc
/// comments and defaults are what `nighthawk operators` prints, so the struct is the single
/// source of truth for the schema.
pub trait Operator: Sized + 'static {
    /// The name used in `operator:`, e.g. `debug/pattern`.
    const NAME: &'static str;
    const DOC: &'static str;
    const INPUTS: &'static [PortDecl];
    const OUTPUTS: &'static [PortDecl];
    type Params: DeserializeOwned + JsonSchema;

    fn new(params: Self::Params, ctx: &mut Context) -> Result<Self, OperatorError>;
    fn on_event(&mut self, event: Event<'_>, ctx: &mut Context) -> Result<(), OperatorError>;

    /// What `nighthawk check` warns about in valid params: things `new` may still refuse at
    /// run time, such as a node that takes commands from unauthenticated parties.
    fn warnings(_params: &Self::Params) -> Vec<String> {
        Vec::new()
    }
}

/// An operator instance behind a vtable, as the runtime drives it.
pub trait DynOperator {
    fn on_event(&mut self, event: Event<'_>, ctx: &mut Context) -> Result<(), OperatorError>;
}

impl<T: Operator> DynOperator for T {
    fn on_event(&mut self, event: Event<'_>, ctx: &mut Context) -> Result<(), OperatorError> {
        Operator::on_event(self, event, ctx)
    }
}

/// A frame as an operator sees it: header and pixels, both still in shared memory.
pub struct Frame<'a> {
    pub(crate) sample: &'a FrameSample,
    pub(crate) received_at: Instant,
}

impl<'a> Frame<'a> {
    pub fn header(&self) -> &'a FrameHeader {
        self.sample.user_header()
    }

    pub fn pixels(&self) -> &'a [u8] {
        self.sample.payload()
    }

    /// When the runtime took the frame off its queue, for latency accounting.
    pub fn received_at(&self) -> Instant {
        self.received_at
    }
}

pub enum InputData<'a> {
    Frame(Frame<'a>),
    Message(Message),
}

pub enum Event<'a> {
    /// Something arrived on the input named `input`.
    Input { input: &'a str, data: InputData<'a> },
    /// The period set with [`Context::set_timer`] has passed.
    Timer,
    /// The node is stopping: the last event it sees; flush reports here.
    Stop,
}

/// An output port type an operator can take from its [`Context`].
pub trait OutputKind: Sized {
    const KIND: MessageKind;
    #[doc(hidden)]
    fn take(port: OutputPort) -> Option<Self>;
}

impl OutputKind for FrameOutput {
    const KIND: MessageKind = MessageKind::Frame;
    fn take(port: OutputPort) -> Option<Self> {
        match port {
            OutputPort::Frame(output) => Some(output),
            _ => None,
        }
    }
}

macro_rules! output_kinds {
    ($($kind:ident),*) => {
        /// Pre-created output ports, waiting for the operator to take them.
        #[doc(hidden)]
        pub enum OutputPort {
            Frame(FrameOutput),
            $($kind(Output<$kind>),)*
        }

        $(impl OutputKind for Output<$kind> {
            const KIND: MessageKind = MessageKind::$kind;
            fn take(port: OutputPort) -> Option<Self> {
                match port {
                    OutputPort::$kind(output) => Some(output),
                    _ => None,
                }
            }
        })*
    };
}

nighthawk_messages::for_each_message!(output_kinds);

/// What an operator can do with the runtime.
pub struct Context {
    pub(crate) node_id: String,
    pub(crate) wired_inputs: Vec<String>,
    pub(crate) graph_name: String,
    pub(crate) outputs: HashMap<String, OutputPort>,
    pub(crate) timer_period: Option<Duration>,
    pub(crate) stop_graph_requested: bool,
}

impl Context {
    pub fn node_id(&self) -> &str {
        &self.node_id
    }

    pub fn graph_name(&self) -> &str {
        &self.graph_name
    }

    /// Whether the graph feeds the input `name` (optional inputs may be left unwired).
    pub fn is_wired(&self, name: &str) -> bool {
        self.wired_inputs.iter().any(|input| input == name)
    }

    /// Takes the output port `name`, typed: `ctx.output::<FrameOutput>("frames")` or
    /// `ctx.output::<Output<Score>>("scores")`. `None` when the graph does not list that output
    /// (an operator may then skip producing it).
    pub fn output<T: OutputKind>(&mut self, name: &str) -> Result<Option<T>, OperatorError> {
        let Some(port) = self.outputs.remove(name) else {
            return Ok(None);
        };
        T::take(port).map(Some).ok_or_else(|| OperatorError::Port {
            port: name.to_owned(),
            reason: format!("is not of type {}", T::KIND),
        })
    }

    /// Calls the operator with [`Event::Timer`] every `period` (zero: on every loop turn, as
    /// fast as the node can go); `None` stops the timer.
    pub fn set_timer(&mut self, period: Option<Duration>) {
        self.timer_period = period;
    }

    /// Asks the launcher to stop the whole graph (for example, the mission is over). The node
    /// keeps running until the launcher stops it in order.
    pub fn stop_graph(&mut self) {
        self.stop_graph_requested = true;
    }
}

/// Lets operators name the message they expect on an input without a `match` per kind.
pub fn expect_message<T: WireMessage>(
    input: &str,
    data: InputData<'_>,
) -> Result<T, OperatorError> {
    match data {
        InputData::Message(message) => {
            T::try_from_message(message).ok_or_else(|| OperatorError::BadInput {
                input: input.to_owned(),
                reason: format!("expected {}", T::KIND),
            })
        }
        InputData::Frame(_) => Err(OperatorError::BadInput {
            input: input.to_owned(),
            reason: format!("expected {}, got a frame", T::KIND),
        }),
    }
}
