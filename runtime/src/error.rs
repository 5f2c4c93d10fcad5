//! Errors of the runtime: graph diagnostics (with file positions) and run-time failures.

use std::fmt;
use std::path::{Path, PathBuf};

use marked_yaml::Span;

/// A position in a graph file; line and column are 1-based, 0 when unknown.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    pub file: PathBuf,
    pub line: usize,
    pub column: usize,
}

impl Location {
    pub fn file_only(file: &Path) -> Self {
        Self {
            file: file.to_path_buf(),
            line: 0,
            column: 0,
        }
    }

    pub fn from_span(file: &Path, span: &Span) -> Self {
        let (line, column) = span.start().map_or((0, 0), |m| (m.line(), m.column()));
        Self {
            file: file.to_path_buf(),
            line,
            column,
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.file.display())
        } else {
            write!(f, "{}:{}:{}", self.file.display(), self.line, self.column)
        }
    }
}

/// What kind of problem a [`Diagnostic`] reports; tests and tools match on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiagnosticKind {
    Io,
    Syntax,
    UnknownKey,
    MissingKey,
    InvalidValue,
    DuplicateId,
    UnknownOperator,
    UnknownParam,
    InvalidParam,
    UnknownInput,
    MissingInput,
    UnknownOutput,
    DanglingInput,
    TypeMismatch,
    PolicyConflict,
}

/// One problem in a graph file: where, which node, what is wrong and what would be right.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Diagnostic {
    pub location: Location,
    pub node: Option<String>,
    pub kind: DiagnosticKind,
    pub message: String,
    pub help: String,
}

impl Diagnostic {
    pub fn new(
        location: Location,
        node: Option<String>,
        kind: DiagnosticKind,
        message: impl Into<String>,
        help: impl Into<String>,
    ) -> Self {
        Self {
            location,
            node,
            kind,
            message: message.into(),
            help: help.into(),
        }
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: ", self.location)?;
        if let Some(node) = &self.node {
            write!(f, "node `{node}`: ")?;
        }
        write!(f, "{}", self.message)?;
        if !self.help.is_empty() {
            write!(f, "\n  help: {}", self.help)?;
        }
        Ok(())
    }
}

/// Every diagnostic of a graph file, printed one after another.
#[derive(Debug, Clone, thiserror::Error)]
pub struct GraphErrors(pub Vec<Diagnostic>);

impl fmt::Display for GraphErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (index, diagnostic) in self.0.iter().enumerate() {
            if index > 0 {
                writeln!(f)?;
            }
            write!(f, "error: {diagnostic}")?;
        }
        write!(
            f,
            "\n{} error{} in the graph",
            self.0.len(),
            if self.0.len() == 1 { "" } else { "s" }
        )
    }
}

/// What an operator reports when it cannot go on. The runtime adds the node id.
#[derive(Debug, thiserror::Error)]
pub enum OperatorError {
    /// A problem in the operator's configuration that validation could not see (a missing
    /// model file, a device that does not open).
    #[error("configuration: {0}")]
    Config(String),
    /// The operator received data it cannot process.
    #[error("bad input on `{input}`: {reason}")]
    BadInput { input: String, reason: String },
    /// A port the operator asked for is not declared or not wired the way it expects.
    #[error("port `{port}`: {reason}")]
    Port { port: String, reason: String },
    #[error("transport: {0}")]
    Transport(#[from] TransportError),
    /// Anything else; the message must say what failed.
    #[error("{0}")]
    Failed(String),
}

/// Failures of the iceoryx2 transport, with the service they concern.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("cannot create iceoryx2 node `{name}`: {reason}")]
    Node { name: String, reason: String },
    #[error("cannot open service `{service}`: {reason}")]
    Service { service: String, reason: String },
    #[error("cannot create a port on `{service}`: {reason}")]
    Port { service: String, reason: String },
    #[error("cannot send on `{service}`: {reason}")]
    Send { service: String, reason: String },
    #[error("cannot receive on `{service}`: {reason}")]
    Receive { service: String, reason: String },
    #[error("frame of {bytes} bytes on `{service}` exceeds the transport maximum of {max} bytes")]
    FrameTooLarge {
        service: String,
        bytes: usize,
        max: usize,
    },
    #[error("waiting for events of node `{node}`: {reason}")]
    Wait { node: String, reason: String },
}

/// `map_err` adapters, one per variant: iceoryx2's errors only say what failed, so the reason
/// is their debug form and the service (or node) is ours.
macro_rules! transport_errors {
    ($($constructor:ident => $variant:ident { $field:ident }),* $(,)?) => {
        impl TransportError {
            $(pub(crate) fn $constructor<E: fmt::Debug>(
                $field: &str,
            ) -> impl FnOnce(E) -> TransportError + '_ {
                move |error| TransportError::$variant {
                    $field: $field.to_owned(),
                    reason: format!("{error:?}"),
                }
            })*
        }
    };
}

transport_errors!(
    node => Node { name },
    service => Service { service },
    port => Port { service },
    send => Send { service },
    receive => Receive { service },
);

/// A node that stopped the graph.
#[derive(Debug, thiserror::Error)]
#[error("node `{node}` failed: {reason}")]
pub struct NodeFailure {
    pub node: String,
    pub reason: String,
}

/// Why a graph run ended badly.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Graph(#[from] GraphErrors),
    #[error("{}", .0.iter().map(ToString::to_string).collect::<Vec<_>>().join("; "))]
    NodesFailed(Vec<NodeFailure>),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("cannot start isolated node `{node}` ({exe}): {reason}")]
    Spawn {
        node: String,
        exe: String,
        reason: String,
    },
    #[error("node `{node}` did not report ready within {seconds} s")]
    StartTimeout { node: String, seconds: u64 },
    #[error("cannot install the signal handler: {0}")]
    Signals(String),
}
