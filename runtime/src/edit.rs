//! Graphs made from graph files: a file's YAML with params set or removed, inputs rewired and
//! nodes dropped, written out as a graph of its own. Tests, the experiment and
//! `nighthawk run --set` start from `dataflow.yaml` or `examples/*.yaml` and say only what
//! differs, so a graph is never typed twice.
//!
//! A path names a place in the file: `name` (the graph's name), or a node id followed by keys
//! into that node, `camera.params.seed`, `camera.inputs.robot`, `optimize.params.motion_blur`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use marked_yaml::types::{MarkedMappingNode, MarkedScalarNode, MarkedSequenceNode};
use marked_yaml::{Node, Span};

/// Why an edit cannot be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EditError {
    #[error("cannot read {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("{source_name}: invalid YAML: {reason}")]
    Yaml { source_name: String, reason: String },
    #[error("{0}: the file is not a graph (a mapping with `name:` and a `nodes:` list)")]
    NotAGraph(String),
    #[error("no node `{node}` (nodes: {known}); check the id in `{edit}`")]
    NoNode {
        node: String,
        known: String,
        edit: String,
    },
    #[error("`{edit}`: `{key}` is not a mapping, so nothing can be set inside it")]
    NotAMapping { edit: String, key: String },
    #[error("`{edit}` is not an edit: write PATH=VALUE (`camera.params.seed=11`)")]
    Malformed { edit: String },
    #[error("`{edit}`: nothing at `{path}` to remove")]
    Missing { edit: String, path: String },
}

/// A graph file's YAML, being edited.
#[derive(Debug, Clone)]
pub struct GraphDocument {
    root: MarkedMappingNode,
    source_name: String,
}

fn scalar(text: &str) -> MarkedScalarNode {
    MarkedScalarNode::new(Span::new_blank(), text.to_owned())
}

fn parse_yaml(source_name: &str, text: &str) -> Result<Node, EditError> {
    let options = marked_yaml::LoaderOptions::default()
        .error_on_duplicate_keys(true)
        .prevent_coercion(false);
    marked_yaml::parse_yaml_with_options(0, text, options).map_err(|error| EditError::Yaml {
        source_name: source_name.to_owned(),
        reason: error.to_string(),
    })
}

/// An inline value: `11`, `[0, 1]`, `{ driver: sim }`, `tcp/127.0.0.1:7447`.
fn parse_value(text: &str) -> Result<Node, EditError> {
    let wrapped = format!("value: {text}");
    let node = parse_yaml("a value", &wrapped)?;
    node.as_mapping()
        .and_then(|mapping| mapping.get_node("value"))
        .cloned()
        .ok_or_else(|| EditError::Yaml {
            source_name: "a value".to_owned(),
            reason: format!("`{text}` is not one YAML value"),
        })
}

impl GraphDocument {
    pub fn load(path: &Path) -> Result<Self, EditError> {
        let text = std::fs::read_to_string(path).map_err(|error| EditError::Read {
            path: path.to_path_buf(),
            reason: error.to_string(),
        })?;
        Self::parse(&path.display().to_string(), &text)
    }

    pub fn parse(source_name: &str, text: &str) -> Result<Self, EditError> {
        let root = match parse_yaml(source_name, text)? {
            Node::Mapping(root) if matches!(root.get_node("nodes"), Some(Node::Sequence(_))) => {
                root
            }
            _ => return Err(EditError::NotAGraph(source_name.to_owned())),
        };
        Ok(Self {
            root,
            source_name: source_name.to_owned(),
        })
    }

    fn nodes(&mut self) -> &mut MarkedSequenceNode {
        match self.root.get_mut(&scalar("nodes")) {
            Some(Node::Sequence(nodes)) => nodes,
            // `parse` admits only documents with a `nodes:` list.
            _ => unreachable!("a GraphDocument has a nodes list"),
        }
    }

    fn node_ids(&mut self) -> Vec<String> {
        self.nodes()
            .iter()
            .filter_map(|node| node.as_mapping()?.get_scalar("id"))
            .map(|id| id.as_str().to_owned())
            .collect()
    }

    /// The mapping a path's first segment names, and the rest of the path.
    fn target<'p>(
        &mut self,
        path: &'p str,
        edit: &str,
    ) -> Result<(&mut MarkedMappingNode, Vec<&'p str>), EditError> {
        let mut segments: Vec<&str> = path.split('.').collect();
        let first = segments.remove(0);
        if first == "name" && segments.is_empty() {
            return Ok((&mut self.root, vec!["name"]));
        }
        let known = self.node_ids().join(", ");
        let node = self
            .nodes()
            .iter_mut()
            .filter_map(Node::as_mapping_mut)
            .find(|node| node.get_scalar("id").is_some_and(|id| id.as_str() == first))
            .ok_or_else(|| EditError::NoNode {
                node: first.to_owned(),
                known,
                edit: edit.to_owned(),
            })?;
        Ok((node, segments))
    }

    /// Sets `path` to the YAML `value`, making the mappings on the way.
    pub fn set(&mut self, path: &str, value: &str) -> Result<&mut Self, EditError> {
        let edit = format!("{path}={value}");
        let value = parse_value(value)?;
        let (mut mapping, segments) = self.target(path, &edit)?;
        let Some((last, parents)) = segments.split_last() else {
            return Err(EditError::Malformed { edit });
        };
        for key in parents {
            // `insert` would move an existing key to the end; the file's order is kept.
            if !mapping.contains_key(*key) {
                mapping.insert(
                    scalar(key),
                    Node::Mapping(MarkedMappingNode::new_empty(Span::new_blank())),
                );
            }
            mapping = mapping
                .get_mut(*key)
                .and_then(Node::as_mapping_mut)
                .ok_or_else(|| EditError::NotAMapping {
                    edit: edit.clone(),
                    key: (*key).to_owned(),
                })?;
        }
        match mapping.get_mut(*last) {
            Some(existing) => *existing = value,
            None => {
                mapping.insert(scalar(last), value);
            }
        }
        Ok(self)
    }

    /// Removes what `path` names.
    pub fn unset(&mut self, path: &str) -> Result<&mut Self, EditError> {
        let edit = format!("unset {path}");
        let (mut mapping, segments) = self.target(path, &edit)?;
        let missing = || EditError::Missing {
            edit: edit.clone(),
            path: path.to_owned(),
        };
        let Some((last, parents)) = segments.split_last() else {
            return Err(EditError::Malformed { edit: edit.clone() });
        };
        for key in parents {
            mapping = mapping
                .get_mut(&scalar(key))
                .and_then(Node::as_mapping_mut)
                .ok_or_else(missing)?;
        }
        mapping
            .remove(&scalar(last))
            .map(drop)
            .ok_or_else(missing)?;
        Ok(self)
    }

    /// Removes node `id`, every input wired from it, and its id from `outputs:` lists nowhere
    /// else (outputs belong to their node).
    pub fn drop_node(&mut self, id: &str) -> Result<&mut Self, EditError> {
        let known = self.node_ids();
        if !known.iter().any(|node| node == id) {
            return Err(EditError::NoNode {
                node: id.to_owned(),
                known: known.join(", "),
                edit: format!("drop {id}"),
            });
        }
        let prefix = format!("{id}/");
        let nodes = self.nodes();
        nodes.retain(|node| {
            node.as_mapping()
                .and_then(|node| node.get_scalar("id"))
                .is_none_or(|node_id| node_id.as_str() != id)
        });
        for node in nodes.iter_mut().filter_map(Node::as_mapping_mut) {
            if let Some(inputs) = node
                .get_mut(&scalar("inputs"))
                .and_then(Node::as_mapping_mut)
            {
                inputs.retain(|_, input| {
                    let source = match input {
                        Node::Scalar(source) => Some(source.as_str()),
                        Node::Mapping(input) => input.get_scalar("source").map(|s| s.as_str()),
                        Node::Sequence(_) => None,
                    };
                    !source.is_some_and(|source| source.starts_with(&prefix))
                });
            }
        }
        Ok(self)
    }

    /// One edit as the CLI writes it: `PATH=VALUE` sets, `-PATH` removes, `!NODE` drops a node.
    pub fn apply(&mut self, edit: &str) -> Result<&mut Self, EditError> {
        if let Some(node) = edit.strip_prefix('!') {
            return self.drop_node(node);
        }
        if let Some(path) = edit.strip_prefix('-') {
            return self.unset(path);
        }
        match edit.split_once('=') {
            Some((path, value)) if !path.is_empty() => self.set(path, value),
            _ => Err(EditError::Malformed {
                edit: edit.to_owned(),
            }),
        }
    }

    /// The graph as YAML, one node per line; every string quoted, so any value survives.
    pub fn to_yaml(&self) -> String {
        let mut out = format!(
            "# Made from {} by nighthawk's graph edits.\n",
            self.source_name
        );
        for (key, value) in self.root.iter() {
            match (key.as_str(), value) {
                ("nodes", Node::Sequence(nodes)) => {
                    out.push_str("nodes:\n");
                    for node in nodes.iter() {
                        let _ = writeln!(out, "  - {}", flow(node));
                    }
                }
                (key, value) => {
                    let _ = writeln!(out, "{}: {}", quote(key), flow(value));
                }
            }
        }
        out
    }

    /// Writes the graph to `path`, for `nighthawk run` and isolated nodes to read.
    pub fn write(&self, path: &Path) -> Result<(), EditError> {
        std::fs::write(path, self.to_yaml()).map_err(|error| EditError::Read {
            path: path.to_path_buf(),
            reason: format!("cannot write: {error}"),
        })
    }
}

fn quote(text: &str) -> String {
    let plain = !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        && !text.starts_with(['-', '.']);
    if plain {
        text.to_owned()
    } else {
        serde_json::Value::String(text.to_owned()).to_string()
    }
}

fn flow(node: &Node) -> String {
    match node {
        Node::Scalar(value) => quote(value.as_str()),
        Node::Sequence(items) => format!(
            "[{}]",
            items.iter().map(flow).collect::<Vec<_>>().join(", ")
        ),
        Node::Mapping(entries) => format!(
            "{{ {} }}",
            entries
                .iter()
                .map(|(key, value)| format!("{}: {}", quote(key.as_str()), flow(value)))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRAPH: &str = "name: g
nodes:
  - id: camera
    operator: capture/sim
    params: { seed: 7, width: 640 }
    inputs: { control: actuate/camera_control, robot: optimize/robot }
    outputs: [frames]
  - id: live
    operator: report/foxglove
    inputs: { frames: { source: camera/frames, queue: lossless } }
  - id: actuate
    operator: actuate
    outputs: [camera_control]
";

    fn reparse(document: &GraphDocument) -> GraphDocument {
        GraphDocument::parse("round trip", &document.to_yaml())
            .unwrap_or_else(|e| panic!("{e}\n{}", document.to_yaml()))
    }

    #[test]
    fn sets_unsets_and_drops_survive_a_round_trip_through_yaml() {
        let mut document = GraphDocument::parse("test", GRAPH).expect("a graph");
        document
            .apply("camera.params.seed=11")
            .and_then(|d| d.apply("camera.params.gait.settle_ms=1"))
            .and_then(|d| d.apply("camera.params.trace=/tmp/a b/trace.csv"))
            .and_then(|d| d.apply("-camera.params.width"))
            .and_then(|d| d.apply("camera.inputs.robot=spot/robot"))
            .and_then(|d| d.apply("name=loop"))
            .and_then(|d| d.apply("!live"))
            .expect("edits apply");
        let graph = crate::graph::Graph::parse(Path::new("edited.yaml"), &document.to_yaml())
            .unwrap_or_else(|e| panic!("{e:?}\n{}", document.to_yaml()));
        assert_eq!(graph.name, "loop");
        assert_eq!(
            graph
                .nodes
                .iter()
                .map(|n| n.id.as_str())
                .collect::<Vec<_>>(),
            ["camera", "actuate"]
        );
        let camera = &graph.nodes[0];
        let params = camera.params.as_mapping().expect("params");
        assert_eq!(params.get_scalar("seed").map(|s| s.as_str()), Some("11"));
        assert_eq!(params.get_scalar("width"), None);
        assert_eq!(
            params.get_scalar("trace").map(|s| s.as_str()),
            Some("/tmp/a b/trace.csv")
        );
        assert_eq!(
            params
                .get_mapping("gait")
                .and_then(|g| g.get_scalar("settle_ms"))
                .map(|s| s.as_str()),
            Some("1")
        );
        let robot = camera
            .inputs
            .iter()
            .find(|i| i.name == "robot")
            .expect("robot");
        assert_eq!(
            (robot.source.node.as_str(), robot.source.output.as_str()),
            ("spot", "robot")
        );
        let body = |yaml: String| yaml.lines().skip(1).collect::<Vec<_>>().join("\n");
        assert_eq!(body(reparse(&document).to_yaml()), body(document.to_yaml()));
        assert!(
            document.to_yaml().contains(
                "\nname: loop\nnodes:\n  - { id: camera, operator: \"capture/sim\", params: {"
            ),
            "the file's order is kept: {}",
            document.to_yaml()
        );
    }

    #[test]
    fn dropping_a_node_unwires_the_inputs_it_fed() {
        let mut document = GraphDocument::parse("test", GRAPH).expect("a graph");
        document.drop_node("camera").expect("drop");
        let yaml = document.to_yaml();
        assert!(!yaml.contains("camera/frames"), "{yaml}");
        assert!(yaml.contains("report/foxglove"), "{yaml}");
    }

    #[test]
    fn a_wrong_edit_names_what_is_wrong() {
        let mut document = GraphDocument::parse("test", GRAPH).expect("a graph");
        let error = document
            .apply("camra.params.seed=1")
            .expect_err("no such node");
        assert!(
            error.to_string().contains("camera, live, actuate"),
            "{error}"
        );
        let error = document
            .apply("-camera.params.nothing")
            .expect_err("nothing there");
        assert!(matches!(error, EditError::Missing { .. }), "{error}");
        let error = document.apply("camera.params").expect_err("no value");
        assert!(matches!(error, EditError::Malformed { .. }), "{error}");
        let error = document
            .apply("camera.params.seed.x=1")
            .expect_err("seed is a scalar");
        assert!(matches!(error, EditError::NotAMapping { .. }), "{error}");
        assert!(matches!(
            GraphDocument::parse("x", "name: x"),
            Err(EditError::NotAGraph(_))
        ));
    }
}
