//! `nighthawk score`: image utility of image files, without a graph.

use std::path::PathBuf;

use anyhow::{bail, Context as _, Result};
use clap::ValueEnum;
use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::PixelFormat;
use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{R2d2, R2d2Config};
use nighthawk_score::{Scorer, ScorerKind};

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum Metric {
    R2d2,
    MeanIntensity,
    Shim,
    Softperc,
    Ewg,
}

#[derive(clap::Args)]
pub struct ScoreArgs {
    /// Image files (PNG, JPEG or TIFF, 8- or 16-bit, grey or colour), or recordings: an MCAP file
    /// from record/mcap or a frames.csv, each of whose frames is scored (as `FILE#INDEX`, with
    /// the exposure, gain and LED power it was taken with).
    #[arg(required = true)]
    pub(crate) images: Vec<PathBuf>,
    /// Metrics to compute (repeat or comma-separate); default: all.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub(crate) metric: Vec<Metric>,
    /// R2D2 model: r2d2, faster2d2, faster2d2-int8 (checked against fp32 on this CPU at load), or a path to an .onnx file.
    #[arg(long, default_value = "r2d2")]
    pub(crate) model: String,
    /// Score at this size (area-average resize), e.g. 160x120; default: the image's own size.
    #[arg(long)]
    pub(crate) size: Option<String>,
    /// ONNX Runtime threads.
    #[arg(long, default_value_t = 1)]
    pub(crate) threads: usize,
    /// One JSON object per image instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
}

fn parse_size(text: &str) -> Result<(usize, usize)> {
    let parsed = text.split_once(['x', 'X']).and_then(|(w, h)| {
        Some((
            w.trim().parse::<usize>().ok()?,
            h.trim().parse::<usize>().ok()?,
        ))
    });
    match parsed {
        Some((w, h)) if w > 0 && h > 0 => Ok((w, h)),
        _ => bail!("--size `{text}` is not WIDTHxHEIGHT (for example 160x120)"),
    }
}

/// One thing to score: an image file, or a recorded frame.
enum Input {
    File(PathBuf),
    Recorded {
        label: String,
        entry: nighthawk_capture::recording::Entry,
    },
}

impl Input {
    fn label(&self) -> String {
        match self {
            Input::File(path) => path.display().to_string(),
            Input::Recorded { label, .. } => label.clone(),
        }
    }

    fn load(&self, size: Option<(usize, usize)>) -> Result<(usize, usize, Vec<u8>)> {
        match self {
            Input::File(path) => load_grey(path, size),
            Input::Recorded { label, entry } => {
                let grey = entry
                    .image
                    .load()
                    .with_context(|| format!("cannot read frame {label}"))?;
                resize_grey(image::DynamicImage::ImageLuma8(grey), size, label)
            }
        }
    }
}

fn is_recording(path: &std::path::Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap") || e.eq_ignore_ascii_case("csv"))
}

/// The arguments with every recording expanded into its frames.
fn inputs(paths: &[PathBuf]) -> Result<Vec<Input>> {
    let mut inputs = Vec::new();
    for path in paths {
        if !is_recording(path) {
            inputs.push(Input::File(path.clone()));
            continue;
        }
        let entries = nighthawk_capture::recording::list(path)
            .with_context(|| format!("cannot read the recording {}", path.display()))?;
        inputs.extend(
            entries
                .into_iter()
                .enumerate()
                .map(|(index, entry)| Input::Recorded {
                    label: format!("{}#{index}", path.display()),
                    entry,
                }),
        );
    }
    Ok(inputs)
}

/// Loads any supported image as 8-bit grey at `size` (or its own size).
fn load_grey(path: &PathBuf, size: Option<(usize, usize)>) -> Result<(usize, usize, Vec<u8>)> {
    let image =
        image::open(path).with_context(|| format!("cannot read image {}", path.display()))?;
    resize_grey(image, size, &path.display().to_string())
}

fn resize_grey(
    image: image::DynamicImage,
    size: Option<(usize, usize)>,
    label: &str,
) -> Result<(usize, usize, Vec<u8>)> {
    let (width, height) = (image.width() as usize, image.height() as usize);
    // 16-bit inputs keep their precision until the resize; everything else goes through 8-bit.
    let (bytes, format) = match &image {
        image::DynamicImage::ImageLuma16(_) | image::DynamicImage::ImageLumaA16(_) => {
            let grey = image.to_luma16();
            (
                grey.as_raw()
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect::<Vec<u8>>(),
                PixelFormat::Mono16,
            )
        }
        image::DynamicImage::ImageLuma8(grey) => (grey.as_raw().clone(), PixelFormat::Mono8),
        other => (other.to_rgb8().into_raw(), PixelFormat::Rgb8),
    };
    let (out_width, out_height) = size.unwrap_or((width, height));
    let resizer = Resizer::new(width, height, out_width, out_height)
        .with_context(|| format!("cannot resize {label} to {out_width}x{out_height}"))?;
    let mut grey = vec![0u8; out_width * out_height];
    resizer.gray(&bytes, width * format.bytes_per_pixel(), format, &mut grey)?;
    Ok((out_width, out_height, grey))
}

pub fn run(args: ScoreArgs) -> Result<()> {
    each_score(&args, |json, row| {
        if args.json {
            println!("{}", serde_json::Value::Object(json));
        } else {
            println!("{row}");
        }
        Ok(())
    })
}

/// Scores every input (every frame of a recording), handing each one's numbers as JSON and as
/// a table row (the table's header is printed first unless `json`).
pub fn each_score(
    args: &ScoreArgs,
    mut on_score: impl FnMut(serde_json::Map<String, serde_json::Value>, String) -> Result<()>,
) -> Result<()> {
    let size = args.size.as_deref().map(parse_size).transpose()?;
    let metrics = if args.metric.is_empty() {
        vec![
            Metric::R2d2,
            Metric::MeanIntensity,
            Metric::Shim,
            Metric::Softperc,
            Metric::Ewg,
        ]
    } else {
        args.metric.clone()
    };
    // R2D2 reports every objective of one network pass; the classic metrics go through the trait.
    let mut r2d2 = None;
    let mut scorers: Vec<(&str, Box<dyn Scorer>)> = Vec::new();
    for metric in &metrics {
        let scorer: Box<dyn Scorer> = match metric {
            Metric::R2d2 => {
                r2d2 = Some(R2d2::new(&R2d2Config {
                    model: args.model.clone(),
                    threads: args.threads,
                    ..R2d2Config::default()
                })?);
                continue;
            }
            Metric::MeanIntensity => {
                Box::new(nighthawk_score::MeanIntensity::build(Default::default())?)
            }
            Metric::Shim => Box::new(nighthawk_score::Shim::build(Default::default())?),
            Metric::Softperc => Box::new(nighthawk_score::SoftPerc::build(Default::default())?),
            Metric::Ewg => Box::new(nighthawk_score::Ewg::build(Default::default())?),
        };
        let label = match metric {
            Metric::R2d2 => unreachable!("handled above"),
            Metric::MeanIntensity => "mean_intensity",
            Metric::Shim => "m_shim",
            Metric::Softperc => "m_softperc",
            Metric::Ewg => "ewg",
        };
        scorers.push((label, scorer));
    }
    const R2D2_COLUMNS: [&str; 6] = [
        "m_feat",
        "mean_repeatability",
        "mean_reliability",
        "keypoints",
        "guarded",
        "snr",
    ];
    if !args.json {
        let mut header = format!("{:<40} {:>9}", "image", "size");
        if r2d2.is_some() {
            for label in R2D2_COLUMNS {
                header.push_str(&format!(" {label:>14}"));
            }
        }
        for (label, _) in &scorers {
            header.push_str(&format!(" {label:>14}"));
        }
        println!("{header}");
    }
    for input in inputs(&args.images)? {
        let (width, height, grey) = input.load(size)?;
        let image = GrayImage::new(width, height, width, &grey)?;
        let label = input.label();
        let mut json = serde_json::Map::new();
        json.insert("image".into(), label.clone().into());
        json.insert("width".into(), width.into());
        json.insert("height".into(), height.into());
        if let Input::Recorded { entry, .. } = &input {
            json.insert("exposure_us".into(), entry.exposure_us.into());
            json.insert("gain_db".into(), entry.gain_db.into());
            json.insert("led_power".into(), entry.led_power.into());
        }
        let mut row = format!("{label:<40} {:>9}", format!("{width}x{height}"));
        if let Some(r2d2) = &mut r2d2 {
            let all = r2d2
                .objectives(&image)
                .with_context(|| format!("R2D2 on {label}"))?;
            let values = [
                all.m_feat.value,
                all.m_feat.mean_repeatability,
                all.m_feat.mean_reliability,
                all.keypoints_per_mpx,
                all.guarded,
                all.image_snr,
            ];
            for (label, value) in R2D2_COLUMNS.iter().zip(values) {
                json.insert((*label).into(), value.into());
                row.push_str(&format!(" {value:>14.6}"));
            }
        }
        for (label, scorer) in &mut scorers {
            let utility = scorer
                .score(&image)
                .with_context(|| format!("{} on {label}", scorer.name()))?;
            json.insert((*label).into(), utility.value.into());
            row.push_str(&format!(" {:>14.6}", utility.value));
        }
        on_score(json, row)?;
    }
    Ok(())
}
