//! The `downsample` operator: area-average resize to the scorer's size, shared memory in and out.

use nighthawk_messages::{FrameHeader, MessageKind, PixelFormat};
use nighthawk_runtime::{
    Context, Event, FrameOutput, InputData, Operator, OperatorError, PortDecl,
};
use schemars::JsonSchema;
use serde::Deserialize;

use crate::resize::ResizerCache;

#[derive(Debug, Clone, Copy, Deserialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum OutputFormat {
    Mono8,
    Rgb8,
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DownsampleParams {
    /// Output width in pixels.
    pub width: u32,
    /// Output height in pixels.
    pub height: u32,
    /// Output layout: mono8 (what the scorers take) or rgb8.
    pub format: OutputFormat,
}

impl Default for DownsampleParams {
    fn default() -> Self {
        Self {
            width: 160,
            height: 120,
            format: OutputFormat::Mono8,
        }
    }
}

pub struct Downsample {
    params: DownsampleParams,
    output: Option<FrameOutput>,
    resizer: ResizerCache,
}

impl Operator for Downsample {
    const NAME: &'static str = "downsample";
    const DOC: &'static str = "Area-average resize (like OpenCV's INTER_AREA) from mono8/mono16/rgb8/bgr8 to mono8 or rgb8.";
    const INPUTS: &'static [PortDecl] = &[PortDecl::required(
        "frames",
        MessageKind::Frame,
        "full-size frames",
    )];
    const OUTPUTS: &'static [PortDecl] = &[PortDecl::required(
        "frames",
        MessageKind::Frame,
        "resized frames, header kept",
    )];
    type Params = DownsampleParams;

    fn new(params: DownsampleParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        if params.width == 0 || params.height == 0 {
            return Err(OperatorError::Config(format!(
                "output size {}x{} is empty; set width and height ≥ 1",
                params.width, params.height
            )));
        }
        Ok(Self {
            output: ctx.output::<FrameOutput>("frames")?,
            params,
            resizer: ResizerCache::default(),
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        let Event::Input {
            data: InputData::Frame(frame),
            ..
        } = event
        else {
            return Ok(());
        };
        let Some(output) = &self.output else {
            return Ok(());
        };
        let header = frame.header();
        let bad_input = |reason: String| OperatorError::BadInput {
            input: "frames".to_owned(),
            reason,
        };
        let format = header.format().map_err(|e| bad_input(e.to_string()))?;
        let (out_width, out_height) = (self.params.width as usize, self.params.height as usize);
        let resizer = self
            .resizer
            .get(
                header.width as usize,
                header.height as usize,
                out_width,
                out_height,
            )
            .map_err(|e| bad_input(e.to_string()))?;
        let out_format = match self.params.format {
            OutputFormat::Mono8 => PixelFormat::Mono8,
            OutputFormat::Rgb8 => PixelFormat::Rgb8,
        };
        let mut loan = output.loan(FrameHeader {
            width: self.params.width,
            height: self.params.height,
            stride_bytes: self.params.width * out_format.bytes_per_pixel() as u32,
            pixel_format: out_format.code(),
            ..*header
        })?;
        let stride = header.stride_bytes as usize;
        match out_format {
            PixelFormat::Rgb8 => resizer.rgb(frame.pixels(), stride, format, loan.pixels_mut()),
            _ => resizer.gray(frame.pixels(), stride, format, loan.pixels_mut()),
        }
        .map_err(|e| bad_input(e.to_string()))?;
        loan.send()?;
        Ok(())
    }
}
