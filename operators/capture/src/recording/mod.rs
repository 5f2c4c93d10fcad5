//! What `capture/replay` plays: a folder of images in name order, or a NightHawk recording — the
//! `frames.csv` that `capture/sim`'s `trace` + `record_frames` (or `nighthawk sim --out`) write,
//! whose rows say how each saved frame was exposed and lit, or an MCAP file from `record/mcap`.

mod mcap;

use std::path::{Path, PathBuf};

/// The name of a recording's CSV in its folder.
pub const RECORDING: &str = "frames.csv";
const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg", "tif", "tiff"];

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(
        "replay path {0} does not exist: set `path` to a folder of PNG/JPEG/TIFF images, a \
         recording's frames.csv or an MCAP file from record/mcap"
    )]
    Missing(PathBuf),
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "no PNG, JPEG or TIFF images in {0} (extensions .png .jpg .jpeg .tif .tiff; subfolders are \
         not searched)"
    )]
    NoImages(PathBuf),
    #[error("{path}, line {line}: {reason}")]
    Csv {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    #[error(
        "recording {0} names no image files (its `file` column is empty): record with capture/sim's \
         `record_frames` beside `trace`, or with `nighthawk sim --out DIR`"
    )]
    NoRecordedFrames(PathBuf),
    #[error("recording {csv}, line {line}: image {image} does not exist")]
    MissingImage {
        csv: PathBuf,
        line: usize,
        image: PathBuf,
    },
    #[error("cannot decode image {path}: {reason}")]
    Decode { path: PathBuf, reason: String },
    #[error("MCAP recording {path}: {reason}")]
    Mcap { path: PathBuf, reason: String },
}

/// Where a frame's pixels are.
#[derive(Debug, Clone, PartialEq)]
pub enum Image {
    /// An image file, decoded when played.
    File(PathBuf),
    /// Pixels read from a recording already.
    Pixels(std::sync::Arc<image::GrayImage>),
}

impl Image {
    /// The frame as 8-bit grey.
    pub fn load(&self) -> Result<image::GrayImage, ReplayError> {
        match self {
            Image::File(path) => decode_mono8(path),
            Image::Pixels(pixels) => Ok(pixels.as_ref().clone()),
        }
    }
}

/// One frame to play, with what the recording says about how it was taken (`None`: not recorded).
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    pub image: Image,
    pub exposure_us: Option<f64>,
    pub gain_db: Option<f32>,
    pub led_power: Option<f32>,
    /// When the frame was captured, on the recording's clock, ns.
    pub capture_time_ns: Option<u64>,
}

impl Entry {
    fn image_only(image: PathBuf) -> Self {
        Self {
            image: Image::File(image),
            exposure_us: None,
            gain_db: None,
            led_power: None,
            capture_time_ns: None,
        }
    }
}

/// What `path` holds, in playing order: a recording (its CSV, or a folder with a frames.csv,
/// which wins over the images beside it: it has their metadata) or a folder of images.
pub fn list(path: &Path) -> Result<Vec<Entry>, ReplayError> {
    if !path.exists() {
        return Err(ReplayError::Missing(path.to_path_buf()));
    }
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
    {
        return mcap::read(path);
    }
    let csv = if path.is_dir() {
        let csv = path.join(RECORDING);
        if !csv.is_file() {
            return list_images(path);
        }
        csv
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&csv).map_err(|source| ReplayError::Read {
        path: csv.clone(),
        source,
    })?;
    read_recording(&csv, &text)
}

fn list_images(dir: &Path) -> Result<Vec<Entry>, ReplayError> {
    let read = |source| ReplayError::Read {
        path: dir.to_path_buf(),
        source,
    };
    let mut images = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(read)? {
        let path = entry.map_err(read)?.path();
        let is_image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if is_image && path.is_file() {
            images.push(path);
        }
    }
    if images.is_empty() {
        return Err(ReplayError::NoImages(dir.to_path_buf()));
    }
    images.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    Ok(images.into_iter().map(Entry::image_only).collect())
}

/// The rows of a recording that name an image, images relative to the CSV's folder. Columns are
/// found by name, so recordings with more (or fewer) metadata columns play too; only `file` is
/// required.
pub fn read_recording(csv: &Path, text: &str) -> Result<Vec<Entry>, ReplayError> {
    let error = |line: usize, reason: String| ReplayError::Csv {
        path: csv.to_path_buf(),
        line,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(index, line)| (index + 1, line));
    let Some((_, header)) = lines.next() else {
        return Err(error(1, "empty: no header line".to_owned()));
    };
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| columns.iter().position(|c| *c == name);
    let file = column("file").ok_or_else(|| {
        error(
            1,
            format!("no `file` column in the header `{header}`: it names each frame's image"),
        )
    })?;
    let (exposure, gain, led) = (
        column("exposure_us"),
        column("gain_db"),
        column("led_power"),
    );
    let base = csv.parent().unwrap_or(Path::new(""));
    let mut entries = Vec::new();
    for (line, row) in lines {
        if row.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        if fields.len() != columns.len() {
            return Err(error(
                line,
                format!(
                    "{} fields where the header has {} (file names with commas are not supported)",
                    fields.len(),
                    columns.len()
                ),
            ));
        }
        if fields[file].is_empty() {
            // A frame that was traced but not saved (`nighthawk sim --every`).
            continue;
        }
        // NaN is how a recording says "not known": the params' defaults apply then.
        let number = |index: Option<usize>| -> Result<Option<f64>, ReplayError> {
            let Some(index) = index else { return Ok(None) };
            let value: f64 = fields[index].parse().map_err(|_| {
                error(
                    line,
                    format!("{} `{}` is not a number", columns[index], fields[index]),
                )
            })?;
            Ok(value.is_finite().then_some(value))
        };
        let image = base.join(fields[file]);
        if !image.is_file() {
            return Err(ReplayError::MissingImage {
                csv: csv.to_path_buf(),
                line,
                image,
            });
        }
        entries.push(Entry {
            image: Image::File(image),
            exposure_us: number(exposure)?,
            gain_db: number(gain)?.map(|v| v as f32),
            led_power: number(led)?.map(|v| v as f32),
            capture_time_ns: None,
        });
    }
    if entries.is_empty() {
        return Err(ReplayError::NoRecordedFrames(csv.to_path_buf()));
    }
    Ok(entries)
}

/// The image as 8-bit grey: colour to luma, 16-bit scaled to 8 bits.
pub fn decode_mono8(path: &Path) -> Result<image::GrayImage, ReplayError> {
    let decode = |reason: String| ReplayError::Decode {
        path: path.to_path_buf(),
        reason,
    };
    image::ImageReader::open(path)
        .map_err(|e| decode(e.to_string()))?
        .with_guessed_format()
        .map_err(|e| decode(e.to_string()))?
        .decode()
        .map(image::DynamicImage::into_luma8)
        .map_err(|e| decode(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nighthawk_sim::{save_png, SimConfig, Simulator, TraceWriter};

    fn grey(width: u32, height: u32, value: u8) -> image::GrayImage {
        image::GrayImage::from_pixel(width, height, image::Luma([value]))
    }

    #[test]
    fn a_folder_plays_its_images_in_name_order() {
        let dir = tempfile::tempdir().expect("temp dir");
        grey(4, 3, 10)
            .save(dir.path().join("frame_010.tif"))
            .expect("tiff");
        grey(4, 3, 2)
            .save(dir.path().join("frame_002.png"))
            .expect("png");
        image::RgbImage::from_pixel(4, 3, image::Rgb([1, 1, 1]))
            .save(dir.path().join("frame_001.JPG"))
            .expect("jpeg");
        std::fs::write(dir.path().join("notes.txt"), "not a frame").expect("txt");
        std::fs::create_dir(dir.path().join("more.png")).expect("a folder named like an image");
        let names: Vec<String> = list(dir.path())
            .expect("images")
            .into_iter()
            .map(|entry| {
                assert_eq!(entry.exposure_us, None);
                let Image::File(path) = entry.image else {
                    panic!("a folder lists files")
                };
                path.file_name()
                    .expect("name")
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        assert_eq!(names, ["frame_001.JPG", "frame_002.png", "frame_010.tif"]);
    }

    #[test]
    fn png_jpeg_and_16_bit_tiff_decode_to_mono8() {
        let dir = tempfile::tempdir().expect("temp dir");
        let png = dir.path().join("a.png");
        let mut pixels = grey(5, 2, 0);
        pixels.put_pixel(4, 1, image::Luma([200]));
        pixels.save(&png).expect("png");
        let decoded = decode_mono8(&png).expect("png decodes");
        assert_eq!(decoded.dimensions(), (5, 2));
        assert_eq!(decoded.get_pixel(4, 1).0, [200]);
        assert_eq!(decoded.get_pixel(0, 0).0, [0]);

        let jpeg = dir.path().join("b.jpeg");
        image::RgbImage::from_pixel(8, 8, image::Rgb([120, 120, 120]))
            .save(&jpeg)
            .expect("jpeg");
        let decoded = decode_mono8(&jpeg).expect("jpeg decodes");
        assert!(decoded.pixels().all(|p| p.0[0].abs_diff(120) <= 2));

        let tiff = dir.path().join("c.tiff");
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(
            3,
            3,
            image::Luma([257 * 100]),
        )
        .save(&tiff)
        .expect("tiff");
        assert!(decode_mono8(&tiff)
            .expect("16-bit tiff decodes")
            .pixels()
            .all(|p| p.0 == [100]));
    }

    #[test]
    fn a_sim_recording_plays_with_its_metadata() {
        // Written the way capture/sim's trace + record_frames write it.
        let dir = tempfile::tempdir().expect("temp dir");
        let frames = dir.path().join("frames");
        std::fs::create_dir(&frames).expect("frames dir");
        let mut sim = Simulator::new(SimConfig {
            width: 32,
            height: 24,
            pipe_length_m: 5.0,
            texture_mm: 20.0,
            threads: 1,
            ..SimConfig::default()
        })
        .expect("sim");
        let csv = dir.path().join(RECORDING);
        let mut trace = TraceWriter::new(std::fs::File::create(&csv).expect("csv")).expect("trace");
        let mut pixels = vec![0u8; sim.frame_bytes()];
        let mut expected = Vec::new();
        for frame in 0..3u32 {
            sim.set_led(0.25 * frame as f32, 0.0);
            let info = sim.render(&mut pixels);
            // The second frame is traced, not saved (`nighthawk sim --every 2`).
            let file = if frame == 1 {
                String::new()
            } else {
                let name = format!("{:06}.png", info.header.seq);
                save_png(&frames.join(&name), &info, &pixels).expect("png");
                expected.push((info.header, pixels.clone()));
                format!("frames/{name}")
            };
            trace.row(&info, &file, "").expect("row");
        }
        trace.flush().expect("flush");

        // The folder and its CSV are the same recording.
        let entries = list(dir.path()).expect("recording");
        assert_eq!(entries, list(&csv).expect("recording"));
        assert_eq!(entries.len(), 2);
        for (entry, (header, pixels)) in entries.iter().zip(&expected) {
            // The trace rounds to its printed precision.
            let close = |a: f64, b: f64, tolerance: f64| (a - b).abs() <= tolerance;
            assert!(close(
                entry.exposure_us.expect("exposure"),
                header.exposure_us,
                0.05
            ));
            assert!(close(
                f64::from(entry.led_power.expect("led")),
                f64::from(header.led_power),
                1e-4
            ));
            assert!(close(
                f64::from(entry.gain_db.expect("gain")),
                f64::from(header.gain_db),
                0.05
            ));
            assert_eq!(entry.image.load().expect("decodes").as_raw(), pixels);
        }
    }

    #[test]
    fn errors_name_the_path_and_the_fix() {
        let dir = tempfile::tempdir().expect("temp dir");
        let missing = dir.path().join("nowhere");
        let error = list(&missing).expect_err("missing").to_string();
        assert!(
            error.contains("nowhere") && error.contains("set `path`"),
            "{error}"
        );

        let error = list(dir.path()).expect_err("empty").to_string();
        assert!(error.contains("no PNG, JPEG or TIFF images in"), "{error}");

        let broken = dir.path().join("broken.png");
        std::fs::write(&broken, "not a png").expect("write");
        let error = decode_mono8(&broken).expect_err("corrupt").to_string();
        assert!(
            error.contains("cannot decode image") && error.contains("broken.png"),
            "{error}"
        );

        let csv = dir.path().join(RECORDING);
        let header = "seq,exposure_us,led_power,file";
        let error = read_recording(&csv, &format!("{header}\n0,100,0.5,gone.png\n"))
            .expect_err("missing image")
            .to_string();
        assert!(
            error.contains("line 2") && error.contains("gone.png"),
            "{error}"
        );
        let error = read_recording(&csv, &format!("{header}\n0,fast,0.5,broken.png\n"))
            .expect_err("bad number")
            .to_string();
        assert!(
            error.contains("line 2: exposure_us `fast` is not a number"),
            "{error}"
        );
        let error = read_recording(&csv, &format!("{header}\n0,100,0.5\n"))
            .expect_err("short row")
            .to_string();
        assert!(error.contains("3 fields where the header has 4"), "{error}");
        let error = read_recording(&csv, "seq,exposure_us\n0,100\n")
            .expect_err("no file column")
            .to_string();
        assert!(error.contains("no `file` column"), "{error}");
        let error = read_recording(&csv, &format!("{header}\n0,100,0.5,\n"))
            .expect_err("nothing saved")
            .to_string();
        assert!(error.contains("names no image files"), "{error}");

        // Columns by name, NaN as "not recorded".
        let entries = read_recording(&csv, "file,led_power\nbroken.png,NaN\n").expect("plays");
        assert_eq!(entries[0].led_power, None);
        assert_eq!(entries[0].exposure_us, None);
    }
}
