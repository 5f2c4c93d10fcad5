//! `record/mcap`: the mission as an MCAP file that Foxglove opens and `capture/replay` plays.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use foxglove::{
    Context as FoxgloveContext, McapCompression, McapWriteOptions, McapWriter, McapWriterHandle,
};
use nighthawk_runtime::{Context, Event, InputData, Operator, OperatorError, PortDecl};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{info, info_span, warn};

use crate::ros2::Ros2Channels;
use nighthawk_foxglove::{self as channels, Channels, ImageEncoding};

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    #[default]
    Zstd,
    None,
}

/// What the file holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Foxglove schemas (`foxglove.RawImage`, NightHawk's JSON messages): every input, and what
    /// capture/replay and `nighthawk score` read.
    #[default]
    Foxglove,
    /// A ROS 2 bag: `sensor_msgs/msg/Image` on /nighthawk/camera/image_raw and a
    /// `diagnostic_msgs/msg/DiagnosticArray` per score on /nighthawk/diagnostics (ros2msg, CDR),
    /// for `ros2 bag`, rosbags and Foxglove.
    Ros2,
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordParams {
    /// The file to write (it must not exist), or a folder (ending in `/`, or existing) to write
    /// `mission-<unix seconds>.mcap` into.
    pub path: PathBuf,
    /// Chunk compression: zstd or none.
    #[serde(default)]
    pub compression: Compression,
    /// Uncompressed bytes per chunk. A killed recording can be read up to its last complete
    /// chunk, so smaller chunks lose less.
    #[serde(default = "default_chunk_bytes")]
    pub chunk_bytes: u64,
    /// Close the chunk and flush to disk at least this often, ms (0: only when chunks fill).
    #[serde(default = "default_flush_ms")]
    pub flush_ms: u64,
    /// Cap on one file's size, bytes (0: none). Past it the recording goes on in
    /// `<name>-1.mcap`, `<name>-2.mcap`, … (`rotate: true`) or stops (`rotate: false`).
    #[serde(default)]
    pub max_file_bytes: u64,
    #[serde(default = "default_rotate")]
    pub rotate: bool,
    /// raw (foxglove.RawImage) or png (foxglove.CompressedImage, lossless); foxglove profile.
    #[serde(default)]
    pub image: ImageEncoding,
    /// foxglove (the default) or ros2.
    #[serde(default)]
    pub profile: Profile,
}

/// The channels of the profile in use.
enum Layout {
    Foxglove(Channels),
    Ros2(Ros2Channels),
}

fn default_chunk_bytes() -> u64 {
    1 << 20
}

fn default_flush_ms() -> u64 {
    1000
}

fn default_rotate() -> bool {
    true
}

/// The file in use and where its successors go.
struct Recording {
    handle: McapWriterHandle<BufWriter<File>>,
    path: PathBuf,
}

pub struct McapRecorder {
    params: RecordParams,
    context: Arc<FoxgloveContext>,
    channels: Layout,
    recording: Option<Recording>,
    /// The first file's path; rotated files are named after it.
    first_path: PathBuf,
    files: u32,
}

fn target_path(path: &Path) -> PathBuf {
    let is_folder = path.is_dir() || path.as_os_str().to_string_lossy().ends_with('/');
    if is_folder {
        let seconds = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        path.join(format!("mission-{seconds}.mcap"))
    } else {
        path.to_path_buf()
    }
}

/// `mission.mcap` → `mission-3.mcap`.
fn rotated_path(first: &Path, index: u32) -> PathBuf {
    let stem = first
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy());
    first.with_file_name(format!("{stem}-{index}.mcap"))
}

impl McapRecorder {
    fn open(&self, path: &Path) -> Result<Recording, OperatorError> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| {
                OperatorError::Config(format!("cannot create {}: {e}", parent.display()))
            })?;
        }
        let options = McapWriteOptions::new()
            .compression(match self.params.compression {
                Compression::Zstd => Some(McapCompression::Zstd),
                Compression::None => None,
            })
            .chunk_size(Some(self.params.chunk_bytes))
            // The header's profile: what ROS 2 readers (rosbags, `ros2 bag`) check for.
            .profile(match self.params.profile {
                Profile::Foxglove => "",
                Profile::Ros2 => "ros2",
            });
        let handle = McapWriter::with_options(options)
            .context(&self.context)
            .create_new_buffered_file(path)
            .map_err(|e| {
                OperatorError::Config(format!(
                    "cannot create the recording {}: {e} (an existing file is never overwritten: remove it, or give a folder)",
                    path.display()
                ))
            })?;
        info!(path = %path.display(), "recording");
        Ok(Recording {
            handle,
            path: path.to_path_buf(),
        })
    }

    fn close(&mut self) -> Result<(), OperatorError> {
        if let Some(recording) = self.recording.take() {
            recording.handle.close().map_err(|e| {
                OperatorError::Failed(format!(
                    "cannot finish the recording {}: {e}",
                    recording.path.display()
                ))
            })?;
        }
        Ok(())
    }

    /// Rotates or stops once the file has passed its cap.
    fn check_size(&mut self) -> Result<(), OperatorError> {
        let Some(recording) = &self.recording else {
            return Ok(());
        };
        if self.params.max_file_bytes == 0 {
            return Ok(());
        }
        let size = std::fs::metadata(&recording.path).map_or(0, |m| m.len());
        if size < self.params.max_file_bytes {
            return Ok(());
        }
        let full = recording.path.clone();
        self.close()?;
        if self.params.rotate {
            let next = rotated_path(&self.first_path, self.files);
            self.files += 1;
            info!(full = %full.display(), next = %next.display(), size, "recording rotated");
            self.recording = Some(self.open(&next)?);
        } else {
            warn!(path = %full.display(), size, "recording reached max_file_bytes and stopped (rotate: false)");
        }
        Ok(())
    }
}

impl Operator for McapRecorder {
    const NAME: &'static str = "record/mcap";
    const DOC: &'static str = "Records frames and every wired message to MCAP (zstd chunks, Foxglove schemas), with size capping or rotation; capture/replay plays it back.";
    const INPUTS: &'static [PortDecl] = channels::INPUTS;
    const OUTPUTS: &'static [PortDecl] = &[];
    type Params = RecordParams;

    fn new(params: RecordParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        if params.chunk_bytes == 0 {
            return Err(OperatorError::Config(
                "chunk_bytes must be ≥ 1 byte".to_owned(),
            ));
        }
        let context = FoxgloveContext::new();
        let channels = match params.profile {
            Profile::Foxglove => Layout::Foxglove(
                Channels::new(&context, params.image)
                    .map_err(|e| OperatorError::Config(e.to_string()))?,
            ),
            Profile::Ros2 => {
                if params.image != ImageEncoding::Raw {
                    return Err(OperatorError::Config(
                        "`image: png` is the foxglove profile's; the ros2 profile writes \
                         sensor_msgs/msg/Image"
                            .to_owned(),
                    ));
                }
                Layout::Ros2(Ros2Channels::new(&context).map_err(OperatorError::Config)?)
            }
        };
        let first_path = target_path(&params.path);
        if params.flush_ms > 0 {
            ctx.set_timer(Some(Duration::from_millis(params.flush_ms)));
        }
        let mut recorder = Self {
            params,
            context,
            channels,
            recording: None,
            first_path: first_path.clone(),
            files: 1,
        };
        recorder.recording = Some(recorder.open(&first_path)?);
        Ok(recorder)
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input { input, data } => {
                if self.recording.is_none() {
                    return Ok(());
                }
                let _span = info_span!("record", input).entered();
                let frame = matches!(data, InputData::Frame(_));
                match &mut self.channels {
                    Layout::Foxglove(channels) => channels
                        .log_input(input, data)
                        .map_err(|e| OperatorError::Failed(e.to_string()))?,
                    Layout::Ros2(channels) => {
                        channels.log_input(data).map_err(OperatorError::Failed)?
                    }
                }
                if frame {
                    self.check_size()?;
                }
                Ok(())
            }
            Event::Timer => {
                if let Some(recording) = &self.recording {
                    recording.handle.flush().map_err(|e| {
                        OperatorError::Failed(format!(
                            "cannot write the recording {}: {e}",
                            recording.path.display()
                        ))
                    })?;
                }
                Ok(())
            }
            Event::Stop => {
                let (frames, messages) = match &self.channels {
                    Layout::Foxglove(channels) => {
                        let counts = channels.counts();
                        if counts.frame_gaps > 0 {
                            warn!(
                                missing = counts.frame_gaps,
                                "frames missing from the recording: wire `frames` with `queue: lossless` to keep every one"
                            );
                        }
                        (counts.frames, counts.messages)
                    }
                    Layout::Ros2(channels) => (channels.frames, channels.messages),
                };
                info!(frames, messages, files = self.files, "recording finished");
                self.close()
            }
        }
    }
}
