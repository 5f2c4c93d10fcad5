//! Finding and loading ONNX Runtime and the project's models.
//!
//! `ort` is built with `load-dynamic`: nothing is downloaded at build time, and the shared library
//! comes from (in this order) `ORT_DYLIB_PATH`, the project's own Python environment that
//! `tools/setup` creates (the `onnxruntime` wheel ships `libonnxruntime.so`), or the system.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;

use crate::ScoreError;

const SETUP_HINT: &str =
    "run tools/setup (it installs the onnxruntime wheel into .venv), or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ 1.23 (the API level NightHawk is built for; JetPack's CUDA and TensorRT builds of 1.23 work, 1.22 aborts inside its execution-provider listing)";

fn venv_candidates(venv: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(venv.join("lib")) else {
        return Vec::new();
    };
    let mut found = Vec::new();
    for python in entries.flatten() {
        let capi = python.path().join("site-packages/onnxruntime/capi");
        let Ok(files) = std::fs::read_dir(&capi) else {
            continue;
        };
        for file in files.flatten() {
            let name = file.file_name().to_string_lossy().into_owned();
            if name.starts_with("libonnxruntime.so") && !name.contains("providers") {
                found.push(file.path());
            }
        }
    }
    found.sort();
    found
}

/// Every place the ONNX Runtime library is looked for, in order.
pub fn runtime_library_candidates() -> Vec<PathBuf> {
    let mut candidates = Vec::new();
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH") {
        candidates.push(PathBuf::from(path));
    }
    let mut venvs: Vec<PathBuf> = nighthawk_runtime::home::candidates()
        .into_iter()
        .map(|home| home.join(".venv"))
        .collect();
    if let Some(venv) = std::env::var_os("VIRTUAL_ENV") {
        venvs.insert(0, PathBuf::from(venv));
    }
    for venv in venvs {
        candidates.extend(venv_candidates(&venv));
    }
    for system in [
        "/usr/lib/libonnxruntime.so",
        "/usr/local/lib/libonnxruntime.so",
        "/usr/lib/x86_64-linux-gnu/libonnxruntime.so",
        "/usr/lib/aarch64-linux-gnu/libonnxruntime.so",
    ] {
        candidates.push(PathBuf::from(system));
    }
    candidates
}

static ENVIRONMENT: OnceLock<Result<(PathBuf, Environment), String>> = OnceLock::new();

/// Loads ONNX Runtime once per process and returns its environment and the library's path.
pub fn environment() -> Result<&'static Environment, ScoreError> {
    let loaded = ENVIRONMENT.get_or_init(|| {
        let candidates = runtime_library_candidates();
        let Some(path) = candidates.iter().find(|path| path.is_file()).cloned() else {
            return Err(format!(
                "no ONNX Runtime library found (looked at: {}); {SETUP_HINT}",
                candidates
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        };
        let builder = ort::init_from(&path)
            .map_err(|error| format!("cannot load {}: {error}; {SETUP_HINT}", path.display()))?;
        let environment = builder.with_name("nighthawk").build().map_err(|error| {
            format!("cannot start ONNX Runtime from {}: {error}", path.display())
        })?;
        tracing::debug!(library = %path.display(), "ONNX Runtime loaded");
        Ok((path, environment))
    });
    match loaded {
        Ok((_, environment)) => Ok(environment),
        Err(reason) => Err(ScoreError::Runtime(reason.clone())),
    }
}

/// The ONNX Runtime library in use, once loaded.
pub fn runtime_library() -> Option<&'static Path> {
    ENVIRONMENT
        .get()
        .and_then(|loaded| loaded.as_ref().ok())
        .map(|(path, _)| path.as_path())
}

/// Where a model named in YAML (`r2d2`, `faster2d2`, their `-desc` variants, `faster2d2-int8`,
/// or a path) lives.
pub fn resolve_model(name: &str) -> Result<PathBuf, ScoreError> {
    let file = match name {
        "r2d2" => "r2d2_WASF_N16.onnx",
        "faster2d2" => "faster2d2_WASF_N16.onnx",
        "r2d2-desc" => "r2d2_WASF_N16_desc.onnx",
        "faster2d2-desc" => "faster2d2_WASF_N16_desc.onnx",
        // INT8 trunk (tools/quantize-r2d2, models/README.md): 2.1x faster here, checked against fp32 at load.
        "faster2d2-int8" => "faster2d2_WASF_N16_int8.onnx",
        path => {
            let path = PathBuf::from(path);
            return if path.is_file() {
                Ok(path)
            } else {
                Err(ScoreError::ModelMissing {
                    looked_at: vec![path],
                })
            };
        }
    };
    let mut directories = Vec::new();
    if let Some(dir) = std::env::var_os("NIGHTHAWK_MODELS") {
        directories.push(PathBuf::from(dir));
    }
    directories.extend(
        nighthawk_runtime::home::candidates()
            .into_iter()
            .map(|home| home.join("models")),
    );
    let looked_at: Vec<PathBuf> = directories.iter().map(|dir| dir.join(file)).collect();
    looked_at
        .iter()
        .find(|path| path.is_file())
        .cloned()
        .ok_or(ScoreError::ModelMissing { looked_at })
}
