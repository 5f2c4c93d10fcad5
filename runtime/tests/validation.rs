//! Every kind of graph error, with its position, node and message.

use std::path::Path;

use nighthawk_messages::{MessageKind, Score};
use nighthawk_runtime::{
    validate, Context, Diagnostic, DiagnosticKind, Event, Graph, Operator, OperatorError, Output,
    PortDecl, Registry,
};
use schemars::JsonSchema;
use serde::Deserialize;

#[derive(Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
struct CameraParams {
    /// Frame rate.
    fps: f64,
    width: u32,
}

struct Camera;
impl Operator for Camera {
    const NAME: &'static str = "test/camera";
    const DOC: &'static str = "frames and scores";
    const INPUTS: &'static [PortDecl] = &[PortDecl::optional(
        "control",
        MessageKind::CameraControl,
        "",
    )];
    const OUTPUTS: &'static [PortDecl] = &[
        PortDecl::required("frames", MessageKind::Frame, ""),
        PortDecl::required("scores", MessageKind::Score, ""),
    ];
    type Params = CameraParams;
    fn new(_: CameraParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        let _scores: Option<Output<Score>> = ctx.output("scores")?;
        Ok(Camera)
    }
    fn on_event(&mut self, _: Event<'_>, _: &mut Context) -> Result<(), OperatorError> {
        Ok(())
    }
}

#[derive(Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
struct NoParams {}

struct Viewer;
impl Operator for Viewer {
    const NAME: &'static str = "test/viewer";
    const DOC: &'static str = "consumes frames";
    const INPUTS: &'static [PortDecl] = &[
        PortDecl::required("frames", MessageKind::Frame, ""),
        PortDecl::optional("scores", MessageKind::Score, ""),
    ];
    const OUTPUTS: &'static [PortDecl] = &[];
    type Params = NoParams;
    fn new(_: NoParams, _: &mut Context) -> Result<Self, OperatorError> {
        Ok(Viewer)
    }
    fn on_event(&mut self, _: Event<'_>, _: &mut Context) -> Result<(), OperatorError> {
        Ok(())
    }
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    registry.register::<Camera>().register::<Viewer>();
    registry
}

/// Parses and validates; returns every diagnostic.
fn diagnostics(yaml: &str) -> Vec<Diagnostic> {
    let path = Path::new("graph.yaml");
    match Graph::parse(path, yaml) {
        Err(diagnostics) => diagnostics,
        Ok(graph) => validate(&graph, &registry()).err().unwrap_or_default(),
    }
}

fn only(yaml: &str, kind: DiagnosticKind) -> Diagnostic {
    let found = diagnostics(yaml);
    assert_eq!(found.len(), 1, "expected one {kind:?}, got {found:#?}");
    assert_eq!(found[0].kind, kind, "{found:#?}");
    found.into_iter().next().unwrap()
}

const GOOD: &str = "\
name: good
nodes:
  - id: cam
    operator: test/camera
    params: { fps: 30, width: 640 }
    outputs: [frames, scores]
  - id: view
    operator: test/viewer
    inputs:
      frames: cam/frames
      scores: { source: cam/scores, queue: lossless, depth: 8 }
";

#[test]
fn a_good_graph_has_no_diagnostics() {
    assert!(diagnostics(GOOD).is_empty(), "{:#?}", diagnostics(GOOD));
}

#[test]
fn yaml_syntax_error_names_line_and_column() {
    let d = only(
        "name: bad\nnodes:\n  - id: [unclosed\n",
        DiagnosticKind::Syntax,
    );
    assert!(d.message.starts_with("invalid YAML"), "{d}");
    assert!(d.location.line >= 3, "{d}");
    assert!(d.to_string().starts_with("graph.yaml:"), "{d}");
}

#[test]
fn unknown_top_level_and_node_keys_are_rejected() {
    let d = only(
        &GOOD.replace("name: good", "name: good\nfoo: 1"),
        DiagnosticKind::UnknownKey,
    );
    assert_eq!((d.location.line, d.location.column), (2, 1));
    assert!(d.help.contains("name, nodes"), "{d}");
    let d = only(
        &GOOD.replace(
            "    operator: test/viewer",
            "    operator: test/viewer\n    colour: red",
        ),
        DiagnosticKind::UnknownKey,
    );
    assert_eq!(d.node.as_deref(), Some("view"));
    assert!(d.message.contains("`colour`"), "{d}");
}

#[test]
fn duplicate_ids_point_at_the_second_node() {
    let yaml = GOOD.replace("id: view", "id: cam");
    let found = diagnostics(&yaml);
    let d = found
        .iter()
        .find(|d| d.kind == DiagnosticKind::DuplicateId)
        .expect("duplicate id reported");
    assert_eq!(d.node.as_deref(), Some("cam"));
    assert_eq!(d.location.line, 7);
    assert!(d.help.contains("line 3"), "{d}");
}

#[test]
fn unknown_operator_lists_the_known_ones() {
    let d = only(
        &GOOD.replace("test/viewer", "test/viewr"),
        DiagnosticKind::UnknownOperator,
    );
    assert_eq!(d.node.as_deref(), Some("view"));
    assert_eq!((d.location.line, d.location.column), (8, 15));
    assert!(d.message.contains("`test/viewr`"));
    assert!(d.help.contains("test/camera, test/viewer"), "{d}");
}

#[test]
fn unknown_param_names_the_allowed_ones() {
    let d = only(
        &GOOD.replace("fps: 30", "fsp: 30"),
        DiagnosticKind::UnknownParam,
    );
    assert_eq!(d.node.as_deref(), Some("cam"));
    assert_eq!(d.location.line, 5);
    assert!(d.message.contains("fsp"), "{d}");
    assert!(d.help.contains("fps, width"), "{d}");
}

#[test]
fn ill_typed_param_is_located_at_the_value() {
    let d = only(
        &GOOD.replace("width: 640", "width: wide"),
        DiagnosticKind::InvalidParam,
    );
    assert_eq!(d.node.as_deref(), Some("cam"));
    assert_eq!((d.location.line, d.location.column), (5, 31));
    assert!(d.message.contains("params"), "{d}");
}

#[test]
fn dangling_inputs_name_the_missing_node_or_output() {
    let d = only(
        &GOOD.replace("frames: cam/frames", "frames: camera/frames"),
        DiagnosticKind::DanglingInput,
    );
    assert!(d.message.contains("no node `camera`"), "{d}");
    assert!(d.help.contains("cam, view"), "{d}");
    let d = only(
        &GOOD.replace("outputs: [frames, scores]", "outputs: [scores]"),
        DiagnosticKind::DanglingInput,
    );
    assert!(d.message.contains("does not list output `frames`"), "{d}");
}

#[test]
fn undeclared_ports_and_missing_required_inputs_are_errors() {
    let d = only(
        &GOOD.replace(
            "outputs: [frames, scores]",
            "outputs: [frames, scores, depth]",
        ),
        DiagnosticKind::UnknownOutput,
    );
    assert!(d.help.contains("frames (Frame)"), "{d}");
    let d = only(
        &GOOD.replace(
            "      frames: cam/frames\n",
            "      frames: cam/frames\n      audio: cam/frames\n",
        ),
        DiagnosticKind::UnknownInput,
    );
    assert!(d.message.contains("no input `audio`"), "{d}");
    let d = only(
        &GOOD.replace("      frames: cam/frames\n", ""),
        DiagnosticKind::MissingInput,
    );
    assert!(d.message.contains("`frames` (Frame)"), "{d}");
}

#[test]
fn message_type_mismatch_names_both_types() {
    // The same edit also mixes queue policies on cam/frames; that is reported separately.
    let found = diagnostics(&GOOD.replace("source: cam/scores", "source: cam/frames"));
    let d = found
        .iter()
        .find(|d| d.kind == DiagnosticKind::TypeMismatch)
        .expect("type mismatch reported");
    assert_eq!(d.node.as_deref(), Some("view"));
    assert!(
        d.message
            .contains("expects Score but `cam/frames` carries Frame"),
        "{d}"
    );
}

#[test]
fn bad_queue_settings_and_mixed_policies_are_rejected() {
    let d = only(
        &GOOD.replace("queue: lossless", "queue: newest"),
        DiagnosticKind::InvalidValue,
    );
    assert!(d.help.contains("latest"), "{d}");
    let d = only(
        &GOOD.replace("depth: 8", "depth: 0"),
        DiagnosticKind::InvalidValue,
    );
    assert!(d.message.contains("depth"), "{d}");
    let mixed = format!(
        "{GOOD}  - id: view2\n    operator: test/viewer\n    inputs:\n      frames: {{ source: cam/frames, queue: lossless }}\n"
    );
    let d = only(&mixed, DiagnosticKind::PolicyConflict);
    assert_eq!(d.node.as_deref(), Some("view2"));
}

#[test]
fn missing_name_and_operator_are_reported() {
    let d = only(
        &GOOD.replace("name: good\n", ""),
        DiagnosticKind::MissingKey,
    );
    assert!(d.message.contains("`name`"), "{d}");
    let d = only(
        &GOOD.replace("    operator: test/viewer\n", ""),
        DiagnosticKind::MissingKey,
    );
    assert!(d.message.contains("`operator`"), "{d}");
}

#[test]
fn cycles_are_legal() {
    let cyclic = "\
name: loop
nodes:
  - id: cam
    operator: test/camera
    inputs: { control: cam/frames }
    outputs: [frames, scores]
";
    // A cycle is fine; only the type of this one is wrong.
    let d = only(cyclic, DiagnosticKind::TypeMismatch);
    assert!(d.message.contains("expects CameraControl"), "{d}");
}
