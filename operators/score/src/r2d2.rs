//! R2D2 through ONNX Runtime: one network pass per frame gives the repeatability and
//! reliability maps every R2D2 objective is computed from.

use std::path::PathBuf;

use ort::session::Session;
use ort::value::TensorRef;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::baseline::GrayImage;
use crate::int8_check::{self, Int8Check, CHECK_KEY};
use crate::onnx::{environment, resolve_model};
use crate::{ScoreError, Scorer, Utility};

/// ImageNet normalisation the R2D2 weights were trained with.
const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];
/// R2D2 describes 16x16 patches; anything smaller has no meaningful output.
pub const MIN_SIDE: usize = 16;

#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ExecutionProvider {
    Cpu,
    Cuda,
    Tensorrt,
}

/// What `score/r2d2` reports as its value, all from the same network pass.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// The paper's M_feat = mean(repeatability) · mean(reliability)².
    Mfeat,
    /// R2D2's own detector: 3×3 local maxima of repeatability with repeatability ≥
    /// `keypoint_repeatability` and reliability ≥ `keypoint_reliability`, per megapixel of the
    /// network's output.
    Keypoints,
    /// `keypoints` × SNR² / (SNR² + `guard_snr`²): the detector count, discounted when the frame
    /// is mostly noise. SNR = √max(σ_image² − σ_noise², 0) / σ_noise, with σ_noise estimated
    /// from the frame itself (Immerkær's Laplacian estimator), so a flat grey frame full of
    /// sensor noise — which R2D2 happily fills with keypoints — scores near zero.
    Guarded,
}

#[derive(Debug, Clone, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct R2d2Config {
    /// guarded (the default: keypoints discounted by the frame's estimated signal-to-noise
    /// ratio; chosen by the metric study, see the README), keypoints (R2D2 detections per
    /// megapixel) or mfeat (the paper's formula).
    pub objective: Objective,
    /// The SNR at which `guarded` keeps half of the keypoint count.
    pub guard_snr: f64,
    /// Keypoint threshold on repeatability (R2D2's extraction default 0.7).
    pub keypoint_repeatability: f32,
    /// Keypoint threshold on reliability (R2D2's extraction default 0.7).
    pub keypoint_reliability: f32,
    /// r2d2, faster2d2 (their -desc variants also output descriptors), faster2d2-int8, or a path to an .onnx file.
    pub model: String,
    /// Execution providers to try, in order; the CPU is always the last resort.
    pub providers: Vec<ExecutionProvider>,
    /// Intra-op threads of ONNX Runtime.
    pub threads: usize,
    /// TensorRT: build fp16 engines. Keep it only where `nighthawk bench score` on the GPU shows
    /// the score within the INT8 check's tolerance of fp32 (not measured here: no GPU).
    pub tensorrt_fp16: bool,
    /// TensorRT: the directory its built engines are cached in (created if missing; relative
    /// to the working directory), so that a second start skips the build. Omitted: no cache.
    pub tensorrt_cache: Option<std::path::PathBuf>,
}

impl Default for R2d2Config {
    fn default() -> Self {
        Self {
            objective: Objective::Guarded,
            guard_snr: 2.0,
            keypoint_repeatability: 0.7,
            keypoint_reliability: 0.7,
            model: "r2d2".to_owned(),
            providers: vec![ExecutionProvider::Cpu],
            threads: 1,
            tensorrt_fp16: false,
            tensorrt_cache: Some("cache/tensorrt".into()),
        }
    }
}

/// SNR² / (SNR² + half²): 1 for a clean frame, ½ at `half`, → 0 for pure noise.
pub fn snr_weight(snr: f64, half: f64) -> f64 {
    let snr2 = snr * snr;
    // A noiseless frame (a near-black one quantised to a few flat levels) has an infinite SNR:
    // ∞/∞ would be a NaN that leaves the frame unscored.
    if snr2.is_infinite() {
        1.0
    } else if snr2 + half * half > 0.0 {
        snr2 / (snr2 + half * half)
    } else {
        0.0
    }
}

/// Every objective `score/r2d2` offers, from one network pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Objectives {
    pub m_feat: Utility,
    pub keypoints_per_mpx: f64,
    pub guarded: f64,
    pub image_snr: f64,
}

/// The network's outputs for one frame.
pub struct R2d2Maps<'a> {
    pub width: usize,
    pub height: usize,
    pub repeatability: &'a [f32],
    pub reliability: &'a [f32],
}

impl R2d2Maps<'_> {
    /// Pixels that are a 3×3 maximum of repeatability (ties count once, at the first) and pass
    /// both thresholds: R2D2's keypoint detector. Border pixels compare with their in-frame
    /// neighbours only.
    pub fn keypoints(&self, min_repeatability: f32, min_reliability: f32) -> usize {
        let (w, h) = (self.width, self.height);
        let rep = self.repeatability;
        let mut count = 0;
        for y in 0..h {
            for x in 0..w {
                let index = y * w + x;
                let value = rep[index];
                if value < min_repeatability || self.reliability[index] < min_reliability {
                    continue;
                }
                let mut is_peak = true;
                'neighbours: for ny in y.saturating_sub(1)..(y + 2).min(h) {
                    for nx in x.saturating_sub(1)..(x + 2).min(w) {
                        let other = ny * w + nx;
                        // A plateau keeps only its first pixel in scan order.
                        if rep[other] > value || (rep[other] == value && other < index) {
                            is_peak = false;
                            break 'neighbours;
                        }
                    }
                }
                count += usize::from(is_peak);
            }
        }
        count
    }

    /// Every objective from this one pass; `image_snr` is the scored frame's
    /// [`GrayImage::snr`].
    pub fn objectives(&self, config: &R2d2Config, image_snr: f64) -> Objectives {
        let keypoints_per_mpx = self.keypoints_per_mpx(config);
        Objectives {
            m_feat: self.m_feat(),
            keypoints_per_mpx,
            guarded: keypoints_per_mpx * snr_weight(image_snr, config.guard_snr),
            image_snr,
        }
    }

    /// R2D2's detections per megapixel of the output maps.
    fn keypoints_per_mpx(&self, config: &R2d2Config) -> f64 {
        let pixels = (self.width * self.height).max(1) as f64;
        let count = self.keypoints(config.keypoint_repeatability, config.keypoint_reliability);
        count as f64 * 1e6 / pixels
    }

    /// The configured objective, with both means beside it; only that objective's work is done
    /// (no NMS for `mfeat`).
    pub fn utility(&self, config: &R2d2Config, image_snr: f64) -> Utility {
        let m_feat = self.m_feat();
        let value = match config.objective {
            Objective::Mfeat => m_feat.value,
            Objective::Keypoints => self.keypoints_per_mpx(config),
            Objective::Guarded => {
                self.keypoints_per_mpx(config) * snr_weight(image_snr, config.guard_snr)
            }
        };
        Utility { value, ..m_feat }
    }

    /// The paper's M_feat = mean(repeatability) · mean(reliability)², with both means.
    pub fn m_feat(&self) -> Utility {
        let repeatability = mean(self.repeatability);
        let reliability = mean(self.reliability);
        Utility {
            value: repeatability * reliability * reliability,
            mean_repeatability: repeatability,
            mean_reliability: reliability,
        }
    }
}

/// Mean in f64 over eight running sums: one sum is a chain of dependent adds, four cycles each,
/// which at 640x480 cost more than the rest of the work around the network pass together.
fn mean(values: &[f32]) -> f64 {
    let mut lanes = [0.0f64; 8];
    let chunks = values.chunks_exact(lanes.len());
    let rest: f64 = chunks.remainder().iter().map(|&v| v as f64).sum();
    for chunk in chunks {
        for (lane, &value) in lanes.iter_mut().zip(chunk) {
            *lane += value as f64;
        }
    }
    (lanes.iter().sum::<f64>() + rest) / values.len().max(1) as f64
}

pub struct R2d2 {
    session: Session,
    config: R2d2Config,
    model_path: PathBuf,
    input: Vec<f32>,
    /// Grey level → normalised value per channel, so preprocessing is three lookups a pixel.
    lookup: [[f32; 256]; 3],
    name: String,
    /// How long the last `session.run` took, so callers can tell ONNX Runtime's time from the
    /// time this wrapper adds around it.
    last_session_run: std::time::Duration,
}

fn session_error(path: &std::path::Path, error: impl std::fmt::Display) -> ScoreError {
    ScoreError::ModelInvalid {
        path: path.to_path_buf(),
        reason: error.to_string(),
    }
}

impl R2d2 {
    pub fn new(config: &R2d2Config) -> Result<R2d2, ScoreError> {
        for (name, threshold) in [
            ("keypoint_repeatability", config.keypoint_repeatability),
            ("keypoint_reliability", config.keypoint_reliability),
        ] {
            if !(0.0..=1.0).contains(&threshold) {
                return Err(ScoreError::Inference(format!(
                    "{name} {threshold} must be in [0, 1]"
                )));
            }
        }
        if !(config.guard_snr.is_finite() && config.guard_snr > 0.0) {
            return Err(ScoreError::Inference(format!(
                "guard_snr {} must be a number > 0",
                config.guard_snr
            )));
        }
        let model_path = resolve_model(&config.model)?;
        let environment = environment()?;
        let mut providers = Vec::new();
        for provider in &config.providers {
            let (name, available, dispatch) = match provider {
                ExecutionProvider::Cpu => continue,
                ExecutionProvider::Cuda => {
                    let available = <ort::ep::CUDA as ort::ep::ExecutionProvider>::is_available()
                        .unwrap_or(false);
                    ("cuda", available, ort::ep::CUDA::default().build())
                }
                ExecutionProvider::Tensorrt => {
                    let available =
                        <ort::ep::TensorRT as ort::ep::ExecutionProvider>::is_available()
                            .unwrap_or(false);
                    let mut tensorrt = ort::ep::TensorRT::default().with_fp16(config.tensorrt_fp16);
                    if let (true, Some(cache)) = (available, &config.tensorrt_cache) {
                        std::fs::create_dir_all(cache).map_err(|error| {
                            ScoreError::Runtime(format!(
                                "cannot create the TensorRT engine cache {}: {error}; set tensorrt_cache to a writable directory",
                                cache.display()
                            ))
                        })?;
                        tensorrt = tensorrt
                            .with_engine_cache(true)
                            .with_engine_cache_path(cache.display())
                            .with_timing_cache(true)
                            .with_timing_cache_path(cache.display());
                    }
                    ("tensorrt", available, tensorrt.build())
                }
            };
            if available {
                providers.push(dispatch);
            } else {
                tracing::warn!(
                    provider = name,
                    "execution provider not available in this ONNX Runtime build; falling back (install onnxruntime-gpu for CUDA/TensorRT)"
                );
            }
        }
        let threads = config.threads.max(1);
        let session = Session::builder(environment)
            .and_then(|builder| builder.with_intra_threads(threads).map_err(Into::into))
            .and_then(|builder| {
                builder
                    .with_execution_providers(providers)
                    .map_err(Into::into)
            })
            .and_then(|mut builder| builder.commit_from_file(&model_path))
            .map_err(|error| session_error(&model_path, error))?;
        for required in ["repeatability", "reliability"] {
            if !session
                .outputs()
                .iter()
                .any(|outlet| outlet.name() == required)
            {
                return Err(session_error(
                    &model_path,
                    format!("the model has no output `{required}`"),
                ));
            }
        }
        let lookup = std::array::from_fn(|channel| {
            std::array::from_fn(|grey| (grey as f32 / 255.0 - MEAN[channel]) / STD[channel])
        });
        let mut scorer = R2d2 {
            session,
            config: config.clone(),
            name: format!("r2d2 ({})", model_path.display()),
            model_path,
            input: Vec::new(),
            lookup,
            last_session_run: std::time::Duration::ZERO,
        };
        scorer.check_int8()?;
        Ok(scorer)
    }

    /// Refuses an INT8 model that does not score the built-in check frames like fp32 on this
    /// CPU's kernels (see [`crate::int8_check`]). Models without the quantiser's metadata are
    /// not checked, except the project's own `faster2d2-int8`, which must carry it.
    fn check_int8(&mut self) -> Result<(), ScoreError> {
        let recorded = self
            .session
            .metadata()
            .ok()
            .and_then(|metadata| metadata.custom(CHECK_KEY));
        let Some(text) = recorded else {
            return if self.config.model == "faster2d2-int8" {
                Err(session_error(
                    &self.model_path,
                    format!(
                        "the INT8 model carries no `{CHECK_KEY}` metadata to check it against fp32; \
                         re-quantise with `.venv/bin/python tools/quantize-r2d2/quantize.py --keep`"
                    ),
                ))
            } else {
                Ok(())
            };
        };
        let check = Int8Check::parse(&self.model_path, &text)?;
        let misses = check.misses(|image| self.infer(image, |maps| maps.m_feat().value))?;
        if misses.is_empty() {
            tracing::debug!(
                model = %self.model_path.display(),
                format = %check.format,
                kernel = int8_check::int8_kernel().unwrap_or("not x86"),
                "INT8 model scores the check frames like fp32"
            );
            return Ok(());
        }
        Err(ScoreError::Int8Inaccurate {
            path: self.model_path.clone(),
            misses,
            tolerance: check.max_relative_error,
            cpu: int8_check::cpu_name(),
            features: int8_check::int8_features(),
            kernel: int8_check::int8_kernel().unwrap_or("not x86"),
        })
    }

    pub fn model_path(&self) -> &std::path::Path {
        &self.model_path
    }

    /// The duration of the last network pass alone (ONNX Runtime's `Run`).
    pub fn last_session_run(&self) -> std::time::Duration {
        self.last_session_run
    }

    /// Every objective of one frame from one network pass (for studies and `nighthawk score`).
    pub fn objectives(&mut self, image: &GrayImage<'_>) -> Result<Objectives, ScoreError> {
        let config = self.config.clone();
        let snr = image.snr();
        self.infer(image, |maps| maps.objectives(&config, snr))
    }

    /// Runs the network and hands its maps to `reduce`.
    pub fn infer<T>(
        &mut self,
        image: &GrayImage<'_>,
        reduce: impl FnOnce(&R2d2Maps<'_>) -> T,
    ) -> Result<T, ScoreError> {
        let (width, height) = (image.width, image.height);
        if width < MIN_SIDE || height < MIN_SIDE {
            return Err(ScoreError::TooSmall {
                width,
                height,
                min: MIN_SIDE,
            });
        }
        let plane = width * height;
        self.input.resize(3 * plane, 0.0);
        for (channel, lookup) in self.lookup.iter().enumerate() {
            let out = &mut self.input[channel * plane..(channel + 1) * plane];
            for (row, out_row) in out.chunks_exact_mut(width).enumerate() {
                let source = &image.pixels[row * image.stride..row * image.stride + width];
                for (value, &grey) in out_row.iter_mut().zip(source) {
                    *value = lookup[grey as usize];
                }
            }
        }
        let tensor =
            TensorRef::from_array_view(([1usize, 3, height, width], self.input.as_slice()))
                .map_err(|error| ScoreError::Inference(error.to_string()))?;
        let started = std::time::Instant::now();
        let outputs = self
            .session
            .run(ort::inputs!["image" => tensor])
            .map_err(|error| ScoreError::Inference(error.to_string()))?;
        self.last_session_run = started.elapsed();
        let extract = |name: &str| -> Result<(usize, usize, &[f32]), ScoreError> {
            let value = outputs
                .get(name)
                .ok_or_else(|| ScoreError::Inference(format!("no output `{name}`")))?;
            let (shape, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|error| ScoreError::Inference(format!("output `{name}`: {error}")))?;
            let dims: Vec<usize> = shape.iter().map(|&d| d.max(0) as usize).collect();
            match dims.as_slice() {
                [1, 1, h, w] if h * w == data.len() => Ok((*w, *h, data)),
                other => Err(ScoreError::Inference(format!(
                    "output `{name}` has shape {other:?}, expected [1, 1, H, W]"
                ))),
            }
        };
        let (w, h, repeatability) = extract("repeatability")?;
        let (_, _, reliability) = extract("reliability")?;
        if reliability.len() != repeatability.len() {
            return Err(ScoreError::Inference(
                "repeatability and reliability differ in size".to_owned(),
            ));
        }
        Ok(reduce(&R2d2Maps {
            width: w,
            height: h,
            repeatability,
            reliability,
        }))
    }
}

impl Scorer for R2d2 {
    fn name(&self) -> &str {
        &self.name
    }

    fn score(&mut self, image: &GrayImage<'_>) -> Result<Utility, ScoreError> {
        let config = self.config.clone();
        let snr = if config.objective == Objective::Guarded {
            image.snr()
        } else {
            f64::NAN
        };
        self.infer(image, |maps| maps.utility(&config, snr))?
            .checked()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_counts_every_value_including_the_tail_past_the_lanes() {
        // 1003 values: 125 full lanes of 8 and a tail of 3 that a lane-only sum would drop.
        let values: Vec<f32> = (0..1003).map(|i| i as f32).collect();
        assert_eq!(mean(&values), 501.0);
        assert_eq!(mean(&[2.0, 4.0]), 3.0);
        assert_eq!(mean(&[]), 0.0);
    }

    #[test]
    fn keypoints_are_thresholded_3x3_maxima_counted_once_per_plateau() {
        #[rustfmt::skip]
        let repeatability = [
            0.1, 0.9, 0.1, 0.1, 0.1,
            0.1, 0.1, 0.1, 0.8, 0.8,
            0.1, 0.1, 0.1, 0.1, 0.1,
            0.75, 0.1, 0.1, 0.1, 0.6,
        ];
        let mut reliability = [0.9f32; 20];
        let maps = R2d2Maps {
            width: 5,
            height: 4,
            repeatability: &repeatability,
            reliability: &reliability,
        };
        // 0.9 peak, the 0.8 plateau once, the 0.75 corner; 0.6 is under the threshold.
        assert_eq!(maps.keypoints(0.7, 0.7), 3);
        reliability[15] = 0.5;
        let maps = R2d2Maps {
            width: 5,
            height: 4,
            repeatability: &repeatability,
            reliability: &reliability,
        };
        assert_eq!(
            maps.keypoints(0.7, 0.7),
            2,
            "an unreliable peak is no keypoint"
        );
        let config = R2d2Config {
            objective: Objective::Keypoints,
            ..R2d2Config::default()
        };
        assert_eq!(maps.utility(&config, f64::NAN).value, 2.0 * 1e6 / 20.0);
        let guarded = R2d2Config {
            objective: Objective::Guarded,
            ..R2d2Config::default()
        };
        assert_eq!(
            maps.utility(&guarded, 2.0).value,
            0.5 * 1e6 / 10.0,
            "at SNR = guard_snr half the keypoints count"
        );
        assert!(maps.utility(&guarded, 0.0).value == 0.0);
        assert_eq!(
            maps.utility(&guarded, f64::INFINITY).value,
            1e6 / 10.0,
            "a noiseless frame keeps all its keypoints"
        );
    }
}
