//! The registry that maps `operator:` names to constructors, and what `nighthawk operators`
//! prints of each.

use std::collections::BTreeMap;

use marked_yaml::Node;

use crate::api::{Context, DynOperator, Operator, PortDecl};
use crate::error::OperatorError;

type ParamsCheck = fn(&Node) -> Result<(), marked_yaml::FromNodeError>;
type Warnings = fn(&Node) -> Vec<String>;
type Constructor = fn(&Node, &mut Context) -> Result<Box<dyn DynOperator>, OperatorError>;

/// What the registry knows of one operator.
#[derive(Clone)]
pub struct OperatorInfo {
    pub name: &'static str,
    pub doc: &'static str,
    pub inputs: &'static [PortDecl],
    pub outputs: &'static [PortDecl],
    pub params_schema: fn() -> schemars::Schema,
    pub(crate) check_params: ParamsCheck,
    pub(crate) warnings: Warnings,
    pub(crate) construct: Constructor,
}

impl OperatorInfo {
    pub fn input(&self, name: &str) -> Option<&PortDecl> {
        self.inputs.iter().find(|port| port.name == name)
    }

    pub fn output(&self, name: &str) -> Option<&PortDecl> {
        self.outputs.iter().find(|port| port.name == name)
    }

    /// The operator's warnings about these params (none if they do not parse: validation
    /// reports that).
    pub fn warnings(&self, params: &Node) -> Vec<String> {
        (self.warnings)(params)
    }
}

fn check_params<T: Operator>(params: &Node) -> Result<(), marked_yaml::FromNodeError> {
    marked_yaml::from_node::<T::Params>(params).map(drop)
}

fn warnings<T: Operator>(params: &Node) -> Vec<String> {
    marked_yaml::from_node::<T::Params>(params)
        .map(|params| T::warnings(&params))
        .unwrap_or_default()
}

fn construct<T: Operator>(
    params: &Node,
    ctx: &mut Context,
) -> Result<Box<dyn DynOperator>, OperatorError> {
    let params = marked_yaml::from_node::<T::Params>(params)
        .map_err(|error| OperatorError::Config(format!("params: {error}")))?;
    Ok(Box::new(T::new(params, ctx)?))
}

fn schema<T: Operator>() -> schemars::Schema {
    schemars::schema_for!(T::Params)
}

#[derive(Clone, Default)]
pub struct Registry {
    operators: BTreeMap<&'static str, OperatorInfo>,
}

impl Registry {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn register<T: Operator>(&mut self) -> &mut Self {
        self.operators.insert(
            T::NAME,
            OperatorInfo {
                name: T::NAME,
                doc: T::DOC,
                inputs: T::INPUTS,
                outputs: T::OUTPUTS,
                params_schema: schema::<T>,
                check_params: check_params::<T>,
                warnings: warnings::<T>,
                construct: construct::<T>,
            },
        );
        self
    }

    pub fn get(&self, name: &str) -> Option<&OperatorInfo> {
        self.operators.get(name)
    }

    pub fn iter(&self) -> impl Iterator<Item = &OperatorInfo> {
        self.operators.values()
    }

    pub fn names(&self) -> Vec<&'static str> {
        self.operators.keys().copied().collect()
    }
}

/// One parameter of an operator, as `nighthawk operators` prints it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ParamDoc {
    pub name: String,
    pub type_name: String,
    pub default: Option<String>,
    pub doc: String,
}

/// Flattens an operator's params schema into rows of name, type, default and doc.
pub fn param_docs(info: &OperatorInfo) -> Vec<ParamDoc> {
    let schema = (info.params_schema)();
    let root = schema.as_value();
    let Some(properties) = root.get("properties").and_then(|p| p.as_object()) else {
        return Vec::new();
    };
    let defaults = root.get("default");
    properties
        .iter()
        .map(|(name, property)| {
            let default = property
                .get("default")
                .or_else(|| defaults.and_then(|d| d.get(name)))
                .map(ToString::to_string);
            ParamDoc {
                name: name.clone(),
                type_name: type_name(property, root),
                default,
                doc: property
                    .get("description")
                    .and_then(|d| d.as_str())
                    .unwrap_or_default()
                    .replace('\n', " "),
            }
        })
        .collect()
}

fn type_name(property: &serde_json::Value, root: &serde_json::Value) -> String {
    if let Some(reference) = property.get("$ref").and_then(|r| r.as_str()) {
        let target = reference
            .strip_prefix("#/$defs/")
            .and_then(|name| root.get("$defs").and_then(|defs| defs.get(name)));
        return match target {
            Some(target) => type_name(target, root),
            None => reference.rsplit('/').next().unwrap_or(reference).to_owned(),
        };
    }
    if let Some(values) = property.get("enum").and_then(|e| e.as_array()) {
        return values
            .iter()
            .map(|v| v.as_str().map_or_else(|| v.to_string(), str::to_owned))
            .collect::<Vec<_>>()
            .join(" | ");
    }
    if let Some(variants) = property
        .get("oneOf")
        .or_else(|| property.get("anyOf"))
        .and_then(|v| v.as_array())
    {
        return variants
            .iter()
            .map(|variant| {
                variant
                    .get("const")
                    .and_then(|c| c.as_str())
                    .map_or_else(|| type_name(variant, root), str::to_owned)
            })
            .collect::<Vec<_>>()
            .join(" | ");
    }
    match property.get("type") {
        Some(serde_json::Value::String(kind)) if kind == "array" => {
            let item = property
                .get("items")
                .map_or_else(|| "any".to_owned(), |items| type_name(items, root));
            match (
                property.get("minItems").and_then(|v| v.as_u64()),
                property.get("maxItems").and_then(|v| v.as_u64()),
            ) {
                (Some(min), Some(max)) if min == max => format!("[{item}; {min}]"),
                _ => format!("[{item}]"),
            }
        }
        Some(serde_json::Value::String(kind)) => {
            match property.get("format").and_then(|f| f.as_str()) {
                Some(format) if kind == "integer" => format.to_owned(),
                _ => kind.clone(),
            }
        }
        Some(serde_json::Value::Array(kinds)) => kinds
            .iter()
            .filter_map(|k| k.as_str())
            .collect::<Vec<_>>()
            .join(" | "),
        _ => "object".to_owned(),
    }
}
