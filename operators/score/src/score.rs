//! The `score/*` operators: one generic node around any [`Scorer`].

use std::marker::PhantomData;

use nighthawk_messages::{MessageKind, PixelFormat, Score};
use nighthawk_runtime::{Context, Event, InputData, Operator, OperatorError, Output, PortDecl};
use schemars::JsonSchema;
use serde::de::DeserializeOwned;
use serde::Deserialize;
use tracing::warn;

use crate::baseline::{self, GrayImage};
use crate::r2d2::{R2d2, R2d2Config};
use crate::{ScoreError, Scorer, Utility};
use nighthawk_downsample::resize::ResizerCache;

/// A family member of `score/*`: its name, docs, params and how to build its scorer.
pub trait ScorerKind: 'static {
    const NAME: &'static str;
    const DOC: &'static str;
    type Params: DeserializeOwned + JsonSchema;
    type Scorer: Scorer;
    fn build(params: Self::Params) -> Result<Self::Scorer, ScoreError>;
}

const INPUTS: &[PortDecl] = &[PortDecl::required(
    "frames",
    MessageKind::Frame,
    "frames at the scoring size (mono8; other formats are converted to grey)",
)];
const OUTPUTS: &[PortDecl] = &[PortDecl::required(
    "scores",
    MessageKind::Score,
    "one Score per scored frame, with the frame's seq and settings",
)];

pub struct ScoreNode<K: ScorerKind> {
    scorer: K::Scorer,
    output: Option<Output<Score>>,
    grey: Vec<u8>,
    /// Converts non-mono8 frames to grey; its tables are kept while the frame size holds.
    converter: ResizerCache,
    unscored: u64,
    kind: PhantomData<K>,
}

/// Grey pixels of a frame: borrowed when it is mono8 already, converted into `scratch` otherwise.
fn grey_view<'a>(
    header: &nighthawk_messages::FrameHeader,
    pixels: &'a [u8],
    scratch: &'a mut Vec<u8>,
    converter: &mut ResizerCache,
) -> Result<GrayImage<'a>, String> {
    let format = header.format().map_err(|e| e.to_string())?;
    let (width, height, stride) = (
        header.width as usize,
        header.height as usize,
        header.stride_bytes as usize,
    );
    if format == PixelFormat::Mono8 {
        return GrayImage::new(width, height, stride, pixels).map_err(|e| e.to_string());
    }
    scratch.resize(width * height, 0);
    converter
        .get(width, height, width, height)
        .and_then(|resizer| resizer.gray(pixels, stride, format, scratch))
        .map_err(|e| e.to_string())?;
    GrayImage::new(width, height, width, scratch).map_err(|e| e.to_string())
}

impl<K: ScorerKind> Operator for ScoreNode<K> {
    const NAME: &'static str = K::NAME;
    const DOC: &'static str = K::DOC;
    const INPUTS: &'static [PortDecl] = INPUTS;
    const OUTPUTS: &'static [PortDecl] = OUTPUTS;
    type Params = K::Params;

    fn new(params: K::Params, ctx: &mut Context) -> Result<Self, OperatorError> {
        let scorer = K::build(params).map_err(|e| OperatorError::Config(e.to_string()))?;
        Ok(Self {
            scorer,
            output: ctx.output::<Output<Score>>("scores")?,
            grey: Vec::new(),
            converter: ResizerCache::default(),
            unscored: 0,
            kind: PhantomData,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        let frame = match event {
            Event::Input {
                data: InputData::Frame(frame),
                ..
            } => frame,
            Event::Stop => {
                if self.unscored > 0 {
                    warn!(
                        frames = self.unscored,
                        "frames could not be scored (see earlier warnings)"
                    );
                }
                return Ok(());
            }
            _ => return Ok(()),
        };
        let header = *frame.header();
        let image = grey_view(&header, frame.pixels(), &mut self.grey, &mut self.converter)
            .map_err(|reason| OperatorError::BadInput {
                input: "frames".to_owned(),
                reason,
            })?;
        let utility = match self.scorer.score(&image) {
            Ok(utility) => utility,
            // Too small a frame is a wiring mistake that will not fix itself.
            Err(error @ ScoreError::TooSmall { .. }) => {
                return Err(OperatorError::BadInput {
                    input: "frames".to_owned(),
                    reason: error.to_string(),
                })
            }
            Err(error) => {
                self.unscored += 1;
                warn!(frame = header.seq, "not scored: {error}");
                return Ok(());
            }
        };
        let Some(output) = &self.output else {
            return Ok(());
        };
        output.send(Score {
            frame_seq: header.seq,
            capture_time_ns: header.capture_time_ns,
            exposure_us: header.exposure_us,
            gain_db: header.gain_db,
            led_power: header.led_power,
            value: utility.value,
            mean_repeatability: utility.mean_repeatability,
            mean_reliability: utility.mean_reliability,
            latency_us: frame.received_at().elapsed().as_secs_f64() * 1e6,
        })?;
        Ok(())
    }
}

/// Baseline metrics take no parameters.
#[derive(Debug, Clone, Default, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

/// A pure function of the grey image as a [`Scorer`].
pub struct MetricScorer {
    name: &'static str,
    metric: fn(&GrayImage<'_>) -> Result<f64, baseline::MetricError>,
}

impl Scorer for MetricScorer {
    fn name(&self) -> &str {
        self.name
    }

    fn score(&mut self, image: &GrayImage<'_>) -> Result<Utility, ScoreError> {
        Utility::of((self.metric)(image)?).checked()
    }
}

macro_rules! metric_kind {
    ($kind:ident, $name:literal, $doc:literal, $metric:expr) => {
        pub struct $kind;
        impl ScorerKind for $kind {
            const NAME: &'static str = $name;
            const DOC: &'static str = $doc;
            type Params = NoParams;
            type Scorer = MetricScorer;
            fn build(_: NoParams) -> Result<MetricScorer, ScoreError> {
                Ok(MetricScorer {
                    name: $name,
                    metric: $metric,
                })
            }
        }
    };
}

metric_kind!(
    MeanIntensity,
    "score/mean-intensity",
    "What auto-exposure optimises: value = −|mean/255 − 0.5| (0 is a 50 % grey frame).",
    |image| baseline::mean_intensity_error(image).map(|error| -error)
);
metric_kind!(
    Shim,
    "score/shim",
    "Gradient information after Shim et al. 2014 (mean log-mapped Sobel magnitude of a blurred frame).",
    baseline::m_shim
);
metric_kind!(
    SoftPerc,
    "score/softperc",
    "Soft-percentile gradient after Zhang et al. 2017 (weighted 70th percentile of squared Scharr gradients at 1/8 size).",
    baseline::m_softperc
);
metric_kind!(
    Ewg,
    "score/ewg",
    "Entropy-weighted gradient after Kim et al. (Sobel magnitude weighted by local 9x9 entropy).",
    baseline::ewg
);

pub struct R2d2Kind;

impl ScorerKind for R2d2Kind {
    const NAME: &'static str = "score/r2d2";
    const DOC: &'static str =
        "R2D2 through ONNX Runtime: M_feat = mean(repeatability) · mean(reliability)².";
    type Params = R2d2Config;
    type Scorer = R2d2;
    fn build(params: R2d2Config) -> Result<R2d2, ScoreError> {
        R2d2::new(&params)
    }
}
