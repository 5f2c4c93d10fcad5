//! Checks a parsed graph against the registry before anything starts.

use nighthawk_messages::MessageKind;

use crate::error::{Diagnostic, DiagnosticKind, GraphErrors, Location};
use crate::graph::{Graph, InputSpec, QueuePolicy};
use crate::ports::MAX_NODES;
use crate::registry::Registry;

/// Default queue depth of a lossless input: deep enough to absorb a burst of scores while the
/// consumer runs an optimiser step, small enough to bound memory.
pub const DEFAULT_LOSSLESS_DEPTH: usize = 64;

/// The queue an input gets once defaults are applied.
pub fn effective_queue(input: &InputSpec, kind: MessageKind) -> (QueuePolicy, usize) {
    let policy = input.queue.unwrap_or(match kind {
        MessageKind::Frame => QueuePolicy::Latest,
        _ => QueuePolicy::Lossless,
    });
    let depth = input.depth.unwrap_or(match policy {
        QueuePolicy::Latest => 1,
        QueuePolicy::Lossless => DEFAULT_LOSSLESS_DEPTH,
    });
    (policy, depth)
}

/// Loads, parses and validates a graph file.
pub fn load_and_validate(
    path: &std::path::Path,
    registry: &Registry,
) -> Result<Graph, GraphErrors> {
    let graph = Graph::load(path).map_err(GraphErrors)?;
    validate(&graph, registry).map_err(GraphErrors)?;
    Ok(graph)
}

/// Every problem of the graph, or `Ok` if it can run.
pub fn validate(graph: &Graph, registry: &Registry) -> Result<(), Vec<Diagnostic>> {
    let mut diagnostics = Vec::new();
    let mut error = |location: &Location, node: &str, kind, message: String, help: String| {
        diagnostics.push(Diagnostic::new(
            location.clone(),
            Some(node.to_owned()),
            kind,
            message,
            help,
        ));
    };

    if let Some(node) = graph.nodes.get(MAX_NODES) {
        error(
            &node.location,
            &node.id,
            DiagnosticKind::InvalidValue,
            format!(
                "the graph has {} nodes; one graph runs at most {MAX_NODES}",
                graph.nodes.len()
            ),
            "split it into graphs that talk over the Zenoh bridge".to_owned(),
        );
    }

    for node in &graph.nodes {
        let Some(info) = registry.get(&node.operator) else {
            error(
                &node.operator_location,
                &node.id,
                DiagnosticKind::UnknownOperator,
                format!("unknown operator `{}`", node.operator),
                format!("known operators: {}", registry.names().join(", ")),
            );
            continue;
        };

        if let Err(problem) = (info.check_params)(&node.params) {
            let location = param_error_location(&graph.file, &node.params, &problem)
                .unwrap_or_else(|| node.location.clone());
            let (kind, help) = match &*problem {
                marked_yaml::Error::UnknownFieldError(_, expected, _) => (
                    DiagnosticKind::UnknownParam,
                    format!("`{}` takes: {}", node.operator, expected.join(", ")),
                ),
                _ => (
                    DiagnosticKind::InvalidParam,
                    format!(
                        "see `nighthawk operators` for the types of `{}`'s params",
                        node.operator
                    ),
                ),
            };
            error(
                &location,
                &node.id,
                kind,
                format!("params: {}", problem.to_string().trim()),
                help,
            );
        }

        for output in &node.outputs {
            if info.output(&output.name).is_none() {
                error(
                    &output.location,
                    &node.id,
                    DiagnosticKind::UnknownOutput,
                    format!("`{}` has no output `{}`", node.operator, output.name),
                    format!("its outputs: {}", port_names(info.outputs)),
                );
            }
        }

        for declared in info.inputs.iter().filter(|port| port.required) {
            if !node.inputs.iter().any(|input| input.name == declared.name) {
                error(
                    &node.location,
                    &node.id,
                    DiagnosticKind::MissingInput,
                    format!(
                        "required input `{}` ({}) is not wired",
                        declared.name, declared.kind
                    ),
                    format!("add `inputs: {{ {}: <node>/<output> }}`", declared.name),
                );
            }
        }

        for input in &node.inputs {
            let Some(declared) = info.input(&input.name) else {
                error(
                    &input.location,
                    &node.id,
                    DiagnosticKind::UnknownInput,
                    format!("`{}` has no input `{}`", node.operator, input.name),
                    format!("its inputs: {}", port_names(info.inputs)),
                );
                continue;
            };
            let Some(producer) = graph.node(&input.source.node) else {
                error(
                    &input.location,
                    &node.id,
                    DiagnosticKind::DanglingInput,
                    format!(
                        "input `{}` comes from `{}`, but there is no node `{}`",
                        input.name, input.source, input.source.node
                    ),
                    format!(
                        "nodes in this graph: {}",
                        graph
                            .nodes
                            .iter()
                            .map(|n| n.id.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                );
                continue;
            };
            if !producer
                .outputs
                .iter()
                .any(|o| o.name == input.source.output)
            {
                error(
                    &input.location,
                    &node.id,
                    DiagnosticKind::DanglingInput,
                    format!(
                        "input `{}` comes from `{}`, but node `{}` does not list output `{}`",
                        input.name, input.source, producer.id, input.source.output
                    ),
                    format!(
                        "`{}` lists: [{}]; add `{}` to its `outputs:` if its operator has it",
                        producer.id,
                        producer
                            .outputs
                            .iter()
                            .map(|o| o.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", "),
                        input.source.output
                    ),
                );
                continue;
            }
            let Some(produced) = registry
                .get(&producer.operator)
                .and_then(|p| p.output(&input.source.output))
            else {
                // The producer's own diagnostics already say what is wrong with it.
                continue;
            };
            if produced.kind != declared.kind {
                error(
                    &input.location,
                    &node.id,
                    DiagnosticKind::TypeMismatch,
                    format!(
                        "input `{}` expects {} but `{}` carries {}",
                        input.name, declared.kind, input.source, produced.kind
                    ),
                    format!(
                        "wire `{}` to an output of type {}",
                        input.name, declared.kind
                    ),
                );
            }
        }
    }

    // One iceoryx2 service per output: its overflow behaviour is shared by all its consumers.
    for producer in &graph.nodes {
        let Some(info) = registry.get(&producer.operator) else {
            continue;
        };
        for output in &producer.outputs {
            let Some(declared) = info.output(&output.name) else {
                continue;
            };
            let policies: Vec<(&str, QueuePolicy, &InputSpec)> = graph
                .consumers_of(&producer.id, &output.name)
                .map(|(consumer, input)| {
                    (
                        consumer.id.as_str(),
                        effective_queue(input, declared.kind).0,
                        input,
                    )
                })
                .collect();
            if let Some((first_node, first_policy, _)) = policies.first() {
                for (node, policy, input) in &policies[1..] {
                    if policy != first_policy {
                        error(
                            &input.location,
                            node,
                            DiagnosticKind::PolicyConflict,
                            format!(
                                "`{}/{}` feeds a {policy} input here and a {first_policy} input of `{first_node}`",
                                producer.id, output.name
                            ),
                            "all consumers of one output must use the same queue policy".to_owned(),
                        );
                    }
                }
            }
        }
    }

    if diagnostics.is_empty() {
        Ok(())
    } else {
        Err(diagnostics)
    }
}

/// Where in `file` a params deserialisation error points, if anywhere. marked-yaml leaves
/// unknown-field errors without a position, so the offending key is looked up in `params`.
pub fn param_error_location(
    file: &std::path::Path,
    params: &marked_yaml::Node,
    error: &marked_yaml::FromNodeError,
) -> Option<Location> {
    let unknown_key_span = match &**error {
        marked_yaml::Error::UnknownFieldError(field, _, _) => find_key_span(params, field),
        _ => None,
    };
    unknown_key_span
        .and_then(|span| span.start().copied())
        .or_else(|| error.start_mark())
        .map(|mark| Location {
            file: file.to_path_buf(),
            line: mark.line(),
            column: mark.column(),
        })
}

/// The first mapping key named `field` anywhere under `node` (params may nest).
fn find_key_span(node: &marked_yaml::Node, field: &str) -> Option<marked_yaml::Span> {
    match node {
        marked_yaml::Node::Mapping(mapping) => mapping.iter().find_map(|(key, value)| {
            if key.as_str() == field {
                Some(*key.span())
            } else {
                find_key_span(value, field)
            }
        }),
        marked_yaml::Node::Sequence(sequence) => {
            sequence.iter().find_map(|item| find_key_span(item, field))
        }
        marked_yaml::Node::Scalar(_) => None,
    }
}

fn port_names(ports: &[crate::api::PortDecl]) -> String {
    if ports.is_empty() {
        return "none".to_owned();
    }
    ports
        .iter()
        .map(|p| format!("{} ({})", p.name, p.kind))
        .collect::<Vec<_>>()
        .join(", ")
}
