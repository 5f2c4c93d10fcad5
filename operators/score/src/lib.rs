//! Image utility scores: R2D2 (M_feat through ONNX Runtime) and classic exposure-control
//! metrics, all behind one [`Scorer`] trait and published by the `score/*` operators.

pub mod baseline;
pub mod int8_check;
pub mod onnx;
pub mod r2d2;
mod score;

use std::path::PathBuf;

pub use score::{Ewg, MeanIntensity, R2d2Kind, ScoreNode, ScorerKind, Shim, SoftPerc};

/// What a scorer says about one frame. `value` is the objective (higher is better); the R2D2
/// means are NaN for scorers that do not compute them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Utility {
    pub value: f64,
    pub mean_repeatability: f64,
    pub mean_reliability: f64,
}

impl Utility {
    pub fn of(value: f64) -> Utility {
        Utility {
            value,
            mean_repeatability: f64::NAN,
            mean_reliability: f64::NAN,
        }
    }

    /// A NaN or infinite objective is an error, never a number that reaches the optimiser.
    pub fn checked(self) -> Result<Utility, ScoreError> {
        if self.value.is_finite() {
            Ok(self)
        } else {
            Err(ScoreError::NotFinite { value: self.value })
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
    #[error(
        "model not found (looked at: {}); export it with `.venv/bin/python tools/export-r2d2/export.py` (or run tools/setup), or point NIGHTHAWK_HOME at the checkout or NIGHTHAWK_MODELS at the models",
        .looked_at.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    ModelMissing { looked_at: Vec<PathBuf> },
    #[error("model {path} cannot be used: {reason}; re-export it with `.venv/bin/python tools/export-r2d2/export.py`")]
    ModelInvalid { path: PathBuf, reason: String },
    #[error(
        "INT8 model {path} is not accurate on this CPU ({cpu}; {features}; ONNX Runtime's int8 kernel here: {kernel}): {}; \
         use the fp32 model (`model: faster2d2`), or re-quantise on this machine with `.venv/bin/python tools/quantize-r2d2/quantize.py --keep`",
        .misses.iter().map(|miss| format!(
            "check frame {} scores M_feat {:.4} against {:.4} in fp32 ({:.1} % off, {:.1} % allowed)",
            miss.frame, miss.m_feat, miss.fp32_m_feat, 100.0 * miss.relative_error(), 100.0 * .tolerance
        )).collect::<Vec<_>>().join("; ")
    )]
    Int8Inaccurate {
        path: PathBuf,
        misses: Vec<int8_check::Miss>,
        tolerance: f64,
        cpu: String,
        features: String,
        kernel: &'static str,
    },
    #[error("inference failed: {0}")]
    Inference(String),
    #[error("a {width}x{height} frame is smaller than the network's {min}x{min} receptive field; downsample less")]
    TooSmall {
        width: usize,
        height: usize,
        min: usize,
    },
    #[error("the score came out as {value}; the frame is not scored")]
    NotFinite { value: f64 },
    #[error(transparent)]
    Metric(#[from] baseline::MetricError),
}

/// Anything that turns a grey frame into a utility.
pub trait Scorer {
    fn name(&self) -> &str;
    fn score(&mut self, image: &baseline::GrayImage<'_>) -> Result<Utility, ScoreError>;
}
