//! The `dataflow.yaml` schema: parsing with source positions, so that every problem found later
//! can name the file, line and column it comes from.

use std::fmt;
use std::path::{Path, PathBuf};

use marked_yaml::{Node, Span};

use crate::error::{Diagnostic, DiagnosticKind, Location};

/// How an input's queue behaves when its consumer falls behind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueuePolicy {
    /// Only the newest sample matters (frames): older ones are overwritten and never delivered.
    Latest,
    /// Nothing is dropped: a full queue makes the producer wait.
    Lossless,
}

impl QueuePolicy {
    pub const fn name(self) -> &'static str {
        match self {
            QueuePolicy::Latest => "latest",
            QueuePolicy::Lossless => "lossless",
        }
    }
}

impl fmt::Display for QueuePolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a node runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProcessMode {
    /// A thread of the launcher's process.
    #[default]
    Thread,
    /// Its own OS process (`nighthawk node …`), so a crash there cannot take the graph down.
    Isolated,
}

/// How a node waits for input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WaitMode {
    /// Sleep until a producer's notification wakes the node (costs a scheduler wake-up, tens of
    /// microseconds on a virtual machine).
    #[default]
    Event,
    /// Busy-poll the inputs: about a microsecond per hop, at the price of a whole core.
    Poll,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RestartPolicy {
    #[default]
    Never,
    OnFailure,
}

/// `node/output`, as written in an input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutputRef {
    pub node: String,
    pub output: String,
}

impl fmt::Display for OutputRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.node, self.output)
    }
}

#[derive(Debug, Clone)]
pub struct InputSpec {
    pub name: String,
    pub source: OutputRef,
    /// `None`: the default for the message kind (latest for frames, lossless otherwise).
    pub queue: Option<QueuePolicy>,
    pub depth: Option<usize>,
    pub location: Location,
}

#[derive(Debug, Clone)]
pub struct OutputSpec {
    pub name: String,
    pub location: Location,
}

#[derive(Debug, Clone)]
pub struct NodeSpec {
    pub id: String,
    pub operator: String,
    pub operator_location: Location,
    /// The `params` mapping as written, kept with its positions for typed deserialisation.
    pub params: Node,
    pub inputs: Vec<InputSpec>,
    pub outputs: Vec<OutputSpec>,
    pub process: ProcessMode,
    pub restart: RestartPolicy,
    pub wait: WaitMode,
    pub location: Location,
}

#[derive(Debug, Clone)]
pub struct Graph {
    pub name: String,
    pub file: PathBuf,
    pub nodes: Vec<NodeSpec>,
}

impl Graph {
    pub fn node(&self, id: &str) -> Option<&NodeSpec> {
        self.nodes.iter().find(|node| node.id == id)
    }

    /// Every input, anywhere in the graph, fed by `node/output`.
    pub fn consumers_of<'a>(
        &'a self,
        node: &'a str,
        output: &'a str,
    ) -> impl Iterator<Item = (&'a NodeSpec, &'a InputSpec)> + 'a {
        self.nodes.iter().flat_map(move |consumer| {
            consumer
                .inputs
                .iter()
                .filter(move |input| input.source.node == node && input.source.output == output)
                .map(move |input| (consumer, input))
        })
    }

    /// Reads and parses a graph file. Structure only: operators and params are checked by
    /// [`crate::validate`].
    pub fn load(path: &Path) -> Result<Graph, Vec<Diagnostic>> {
        let text = std::fs::read_to_string(path).map_err(|error| {
            vec![Diagnostic::new(
                Location::file_only(path),
                None,
                DiagnosticKind::Io,
                format!("cannot read the graph file: {error}"),
                "pass the path of an existing dataflow.yaml (default: ./dataflow.yaml)",
            )]
        })?;
        Graph::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Graph, Vec<Diagnostic>> {
        let parser = Parser {
            file: path.to_path_buf(),
            diagnostics: Vec::new(),
        };
        parser.parse(text)
    }
}

/// Names must be usable as iceoryx2 service name parts and Zenoh key chunks.
pub fn is_valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

struct Parser {
    file: PathBuf,
    diagnostics: Vec<Diagnostic>,
}

const TOP_LEVEL_KEYS: &[&str] = &["name", "nodes"];
const NODE_KEYS: &[&str] = &[
    "id", "operator", "params", "inputs", "outputs", "process", "restart", "wait",
];
const INPUT_KEYS: &[&str] = &["source", "queue", "depth"];

impl Parser {
    fn at(&self, span: &Span) -> Location {
        Location::from_span(&self.file, span)
    }

    fn error(
        &mut self,
        span: &Span,
        node: Option<&str>,
        kind: DiagnosticKind,
        message: impl Into<String>,
        help: impl Into<String>,
    ) {
        let location = self.at(span);
        self.diagnostics.push(Diagnostic::new(
            location,
            node.map(str::to_owned),
            kind,
            message,
            help,
        ));
    }

    fn reject_unknown_keys(
        &mut self,
        mapping: &marked_yaml::types::MarkedMappingNode,
        allowed: &[&str],
        node: Option<&str>,
        what: &str,
    ) {
        for key in mapping.keys() {
            if !allowed.contains(&key.as_str()) {
                self.error(
                    key.span(),
                    node,
                    DiagnosticKind::UnknownKey,
                    format!("unknown key `{}` in {what}", key.as_str()),
                    format!("allowed keys: {}", allowed.join(", ")),
                );
            }
        }
    }

    fn parse(mut self, text: &str) -> Result<Graph, Vec<Diagnostic>> {
        let options = marked_yaml::LoaderOptions::default()
            .error_on_duplicate_keys(true)
            .prevent_coercion(false)
            .toplevel_mapping();
        let root = match marked_yaml::parse_yaml_with_options(0, text, options) {
            Ok(root) => root,
            Err(error) => {
                let (line, column) = load_error_position(&error);
                return Err(vec![Diagnostic::new(
                    Location {
                        file: self.file.clone(),
                        line,
                        column,
                    },
                    None,
                    DiagnosticKind::Syntax,
                    format!("invalid YAML: {}", strip_marker_prefix(&error.to_string())),
                    "fix the YAML syntax; the file must be a mapping with `name:` and `nodes:`",
                )]);
            }
        };
        let Some(top) = root.as_mapping() else {
            self.error(
                root.span(),
                None,
                DiagnosticKind::Syntax,
                "the top level is not a mapping",
                "start the file with `name: <graph name>` and `nodes:`",
            );
            return Err(self.diagnostics);
        };
        self.reject_unknown_keys(top, TOP_LEVEL_KEYS, None, "the graph");

        let name = match top.get_scalar("name") {
            Some(name) if is_valid_name(name.as_str()) => name.as_str().to_owned(),
            Some(name) => {
                self.error(
                    name.span(),
                    None,
                    DiagnosticKind::InvalidValue,
                    format!("graph name `{}` is not a valid name", name.as_str()),
                    "use 1–64 characters from a–z, A–Z, 0–9, `_` and `-`",
                );
                String::new()
            }
            None => {
                self.error(
                    top.span(),
                    None,
                    DiagnosticKind::MissingKey,
                    "the graph has no `name`",
                    "add `name: <graph name>` at the top level",
                );
                String::new()
            }
        };

        let mut nodes = Vec::new();
        match top.get_node("nodes") {
            Some(Node::Sequence(sequence)) => {
                for entry in sequence.iter() {
                    if let Some(node) = self.parse_node(entry) {
                        nodes.push(node);
                    }
                }
            }
            Some(other) => self.error(
                other.span(),
                None,
                DiagnosticKind::InvalidValue,
                "`nodes` is not a list",
                "write `nodes:` followed by `- id: …` entries",
            ),
            None => self.error(
                top.span(),
                None,
                DiagnosticKind::MissingKey,
                "the graph has no `nodes`",
                "add a `nodes:` list",
            ),
        }

        let mut seen: Vec<(&str, &Location)> = Vec::new();
        let mut duplicates = Vec::new();
        for node in &nodes {
            if let Some((_, first)) = seen.iter().find(|(id, _)| *id == node.id) {
                duplicates.push(Diagnostic::new(
                    node.location.clone(),
                    Some(node.id.clone()),
                    DiagnosticKind::DuplicateId,
                    format!("duplicate node id `{}`", node.id),
                    format!(
                        "node ids must be unique; `{}` is already used at line {}",
                        node.id, first.line
                    ),
                ));
            } else {
                seen.push((&node.id, &node.location));
            }
        }
        self.diagnostics.extend(duplicates);

        if self.diagnostics.is_empty() {
            Ok(Graph {
                name,
                file: self.file,
                nodes,
            })
        } else {
            Err(self.diagnostics)
        }
    }

    fn parse_node(&mut self, entry: &Node) -> Option<NodeSpec> {
        let Some(mapping) = entry.as_mapping() else {
            self.error(
                entry.span(),
                None,
                DiagnosticKind::InvalidValue,
                "a node entry is not a mapping",
                "each node is `- id: …` with `operator:`, optional `params:`, `inputs:`, `outputs:`",
            );
            return None;
        };
        let id = match mapping.get_scalar("id") {
            Some(id) if is_valid_name(id.as_str()) => id.as_str().to_owned(),
            Some(id) => {
                self.error(
                    id.span(),
                    None,
                    DiagnosticKind::InvalidValue,
                    format!("node id `{}` is not a valid name", id.as_str()),
                    "use 1–64 characters from a–z, A–Z, 0–9, `_` and `-`",
                );
                return None;
            }
            None => {
                self.error(
                    mapping.span(),
                    None,
                    DiagnosticKind::MissingKey,
                    "a node has no `id`",
                    "add `id: <unique name>` to the node",
                );
                return None;
            }
        };
        self.reject_unknown_keys(mapping, NODE_KEYS, Some(&id), "a node");

        let (operator, operator_location) = match mapping.get_scalar("operator") {
            Some(operator) => (operator.as_str().to_owned(), self.at(operator.span())),
            None => {
                self.error(
                    mapping.span(),
                    Some(&id),
                    DiagnosticKind::MissingKey,
                    "the node has no `operator`",
                    "add `operator: <name>`; `nighthawk operators` lists them",
                );
                return None;
            }
        };

        let params = match mapping.get_node("params") {
            Some(params @ Node::Mapping(_)) => params.clone(),
            Some(other) => {
                self.error(
                    other.span(),
                    Some(&id),
                    DiagnosticKind::InvalidParam,
                    "`params` is not a mapping",
                    "write `params: { key: value, … }`",
                );
                return None;
            }
            None => Node::Mapping(marked_yaml::types::MarkedMappingNode::new_empty(
                *mapping.span(),
            )),
        };

        let inputs = self.parse_inputs(mapping.get_node("inputs"), &id);
        let outputs = self.parse_outputs(mapping.get_node("outputs"), &id);

        let process = match mapping.get_scalar("process") {
            None => ProcessMode::Thread,
            Some(value) => match value.as_str() {
                "thread" => ProcessMode::Thread,
                "isolated" => ProcessMode::Isolated,
                other => {
                    self.error(
                        value.span(),
                        Some(&id),
                        DiagnosticKind::InvalidValue,
                        format!("unknown process mode `{other}`"),
                        "allowed: `thread` (default) or `isolated`",
                    );
                    ProcessMode::Thread
                }
            },
        };
        let wait = match mapping.get_scalar("wait") {
            None => WaitMode::Event,
            Some(value) => match value.as_str() {
                "event" => WaitMode::Event,
                "poll" => WaitMode::Poll,
                other => {
                    self.error(
                        value.span(),
                        Some(&id),
                        DiagnosticKind::InvalidValue,
                        format!("unknown wait mode `{other}`"),
                        "allowed: `event` (default: sleep until notified) or `poll` (busy-wait, lowest latency)",
                    );
                    WaitMode::Event
                }
            },
        };
        let restart = match mapping.get_scalar("restart") {
            None => RestartPolicy::Never,
            Some(value) => match value.as_str() {
                "never" => RestartPolicy::Never,
                "on-failure" => RestartPolicy::OnFailure,
                other => {
                    self.error(
                        value.span(),
                        Some(&id),
                        DiagnosticKind::InvalidValue,
                        format!("unknown restart policy `{other}`"),
                        "allowed: `never` (default) or `on-failure`",
                    );
                    RestartPolicy::Never
                }
            },
        };

        Some(NodeSpec {
            location: self.at(mapping.span()),
            id,
            operator,
            operator_location,
            params,
            inputs,
            outputs,
            process,
            restart,
            wait,
        })
    }

    fn parse_source(
        &mut self,
        value: &marked_yaml::types::MarkedScalarNode,
        id: &str,
    ) -> Option<OutputRef> {
        match value.as_str().split_once('/') {
            Some((node, output)) if is_valid_name(node) && is_valid_name(output) => {
                Some(OutputRef {
                    node: node.to_owned(),
                    output: output.to_owned(),
                })
            }
            _ => {
                self.error(
                    value.span(),
                    Some(id),
                    DiagnosticKind::InvalidValue,
                    format!("input source `{}` is not `node/output`", value.as_str()),
                    "write the producing node's id and its output name, e.g. `camera/frames`",
                );
                None
            }
        }
    }

    fn parse_inputs(&mut self, inputs: Option<&Node>, id: &str) -> Vec<InputSpec> {
        let mapping = match inputs {
            None => return Vec::new(),
            Some(Node::Mapping(mapping)) => mapping,
            Some(other) => {
                self.error(
                    other.span(),
                    Some(id),
                    DiagnosticKind::InvalidValue,
                    "`inputs` is not a mapping",
                    "write `inputs: { name: node/output }` or `name: { source: node/output, queue: latest }`",
                );
                return Vec::new();
            }
        };
        let mut specs = Vec::new();
        for (key, value) in mapping.iter() {
            let location = self.at(key.span());
            let name = key.as_str().to_owned();
            let spec = match value {
                Node::Scalar(source) => self.parse_source(source, id).map(|source| InputSpec {
                    name,
                    source,
                    queue: None,
                    depth: None,
                    location,
                }),
                Node::Mapping(detail) => {
                    self.reject_unknown_keys(detail, INPUT_KEYS, Some(id), "an input");
                    let source = match detail.get_scalar("source") {
                        Some(source) => self.parse_source(source, id),
                        None => {
                            self.error(
                                detail.span(),
                                Some(id),
                                DiagnosticKind::MissingKey,
                                format!("input `{name}` has no `source`"),
                                "add `source: node/output`",
                            );
                            None
                        }
                    };
                    let queue = match detail.get_scalar("queue") {
                        None => None,
                        Some(queue) => match queue.as_str() {
                            "latest" => Some(QueuePolicy::Latest),
                            "lossless" => Some(QueuePolicy::Lossless),
                            other => {
                                self.error(
                                    queue.span(),
                                    Some(id),
                                    DiagnosticKind::InvalidValue,
                                    format!("unknown queue policy `{other}` on input `{name}`"),
                                    "allowed: `latest` (only the newest sample) or `lossless` (nothing dropped)",
                                );
                                None
                            }
                        },
                    };
                    let depth = match detail.get_scalar("depth") {
                        None => None,
                        Some(depth) => match depth.as_str().parse::<usize>() {
                            Ok(depth) if (1..=1024).contains(&depth) => Some(depth),
                            _ => {
                                self.error(
                                    depth.span(),
                                    Some(id),
                                    DiagnosticKind::InvalidValue,
                                    format!("queue depth `{}` on input `{name}` is not an integer in 1..=1024", depth.as_str()),
                                    "use a small positive integer; frames need only 1",
                                );
                                None
                            }
                        },
                    };
                    source.map(|source| InputSpec {
                        name,
                        source,
                        queue,
                        depth,
                        location,
                    })
                }
                Node::Sequence(other) => {
                    self.error(
                        other.span(),
                        Some(id),
                        DiagnosticKind::InvalidValue,
                        format!("input `{name}` is a list"),
                        "an input has exactly one source: `name: node/output`",
                    );
                    None
                }
            };
            specs.extend(spec);
        }
        specs
    }

    fn parse_outputs(&mut self, outputs: Option<&Node>, id: &str) -> Vec<OutputSpec> {
        let sequence = match outputs {
            None => return Vec::new(),
            Some(Node::Sequence(sequence)) => sequence,
            Some(other) => {
                self.error(
                    other.span(),
                    Some(id),
                    DiagnosticKind::InvalidValue,
                    "`outputs` is not a list",
                    "write `outputs: [name, …]`",
                );
                return Vec::new();
            }
        };
        let mut specs = Vec::new();
        for entry in sequence.iter() {
            match entry.as_scalar() {
                Some(name) if is_valid_name(name.as_str()) => specs.push(OutputSpec {
                    name: name.as_str().to_owned(),
                    location: self.at(name.span()),
                }),
                _ => self.error(
                    entry.span(),
                    Some(id),
                    DiagnosticKind::InvalidValue,
                    "an output is not a plain name",
                    "outputs are names like `frames`, from the operator's declared outputs",
                ),
            }
        }
        specs
    }
}

fn load_error_position(error: &marked_yaml::LoadError) -> (usize, usize) {
    use marked_yaml::LoadError::*;
    let marker = match error {
        TopLevelMustBeMapping(m)
        | TopLevelMustBeSequence(m)
        | UnexpectedAnchor(m)
        | MappingKeyMustBeScalar(m)
        | UnexpectedTag(m)
        | ScanError(m, _) => Some(*m),
        DuplicateKey(inner) => inner.key.span().start().copied(),
    };
    marker.map_or((0, 0), |m| (m.line(), m.column()))
}

/// marked-yaml prefixes messages with its own `source:line:column`; ours says it better.
fn strip_marker_prefix(message: &str) -> String {
    let mut parts = message.splitn(4, ':');
    let looks_like_marker = message
        .split(':')
        .take(3)
        .all(|part| !part.is_empty() && part.trim().chars().all(|c| c.is_ascii_digit()));
    if looks_like_marker {
        parts.nth(3).unwrap_or(message).trim().to_owned()
    } else {
        message.to_owned()
    }
}
