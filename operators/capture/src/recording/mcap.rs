//! Reading a `record/mcap` recording back as frames: the images of `/camera/image`
//! (`foxglove.RawImage`, or PNG `foxglove.CompressedImage`) with the exposure, gain and LED power
//! of each frame's `/camera/header`.
//!
//! A recording whose writer was killed has no summary and may end inside a chunk: it is read up
//! to its last complete chunk, with a warning saying how many frames that kept. The decoded
//! frames are held in memory (N frames of W×H take N·W·H bytes): cap long missions with
//! `record/mcap`'s `max_file_bytes` and replay the files one by one.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use foxglove::messages::{CompressedImage, RawImage};
use foxglove::Decode;
use nighthawk_messages::recording::{HEADER_TOPIC, IMAGE_TOPIC};
use serde::Deserialize;
use tracing::warn;

use super::{Entry, Image, ReplayError};

/// The fields of a recorded frame header the replay uses (NaN was written as null).
#[derive(Deserialize)]
struct RecordedHeader {
    seq: u64,
    capture_time_ns: u64,
    exposure_us: Option<f64>,
    gain_db: Option<f32>,
    led_power: Option<f32>,
}

pub fn read(path: &Path) -> Result<Vec<Entry>, ReplayError> {
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let recording = decode(path, &bytes)?;
    if let Some(reason) = recording.incomplete {
        warn!(
            path = %path.display(),
            frames = recording.entries.len(),
            "the recording ends in an incomplete record ({reason}): a killed writer; playing the frames of its complete chunks"
        );
    }
    Ok(recording.entries)
}

/// The frames of a recording and, when its writer did not finish it, why it is incomplete.
struct Recording {
    entries: Vec<Entry>,
    incomplete: Option<String>,
}

fn decode(path: &Path, bytes: &[u8]) -> Result<Recording, ReplayError> {
    let error = |reason: String| ReplayError::Mcap {
        path: path.to_path_buf(),
        reason,
    };
    let stream =
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| error(format!("not an MCAP file ({e})")))?;
    let mut images = Vec::new();
    let mut headers: HashMap<u64, RecordedHeader> = HashMap::new();
    let mut truncated = None;
    for message in stream {
        let message = match message {
            Ok(message) => message,
            Err(e) => {
                truncated = Some(e.to_string());
                break;
            }
        };
        let schema = message.channel.schema.as_ref().map(|s| s.name.as_str());
        match (message.channel.topic.as_str(), schema) {
            (IMAGE_TOPIC, Some("foxglove.RawImage")) => {
                let raw = RawImage::decode(message.data.as_ref()).map_err(|e| {
                    error(format!("a {IMAGE_TOPIC} message is not a RawImage: {e}"))
                })?;
                images.push((
                    raw.timestamp.map(|t| t.total_nanos()),
                    raw_to_grey(&raw).map_err(&error)?,
                ));
            }
            (IMAGE_TOPIC, Some("foxglove.CompressedImage")) => {
                let compressed = CompressedImage::decode(message.data.as_ref()).map_err(|e| {
                    error(format!(
                        "a {IMAGE_TOPIC} message is not a CompressedImage: {e}"
                    ))
                })?;
                let grey = image::load_from_memory(&compressed.data)
                    .map_err(|e| {
                        error(format!("cannot decode a {} frame: {e}", compressed.format))
                    })?
                    .into_luma8();
                images.push((compressed.timestamp.map(|t| t.total_nanos()), grey));
            }
            (HEADER_TOPIC, _) => {
                let header: RecordedHeader =
                    serde_json::from_slice(&message.data).map_err(|e| {
                        error(format!(
                            "a {HEADER_TOPIC} message is not a frame header: {e}"
                        ))
                    })?;
                headers.insert(header.capture_time_ns, header);
            }
            _ => {}
        }
    }
    // A writer killed between two records leaves a file that streams without error but has
    // no footer or closing magic; it is as incomplete as one cut inside a chunk.
    if truncated.is_none() && !bytes.ends_with(mcap::MAGIC) {
        truncated = Some("no footer or closing magic".to_string());
    }
    if images.is_empty() {
        return Err(error(format!(
            "no frames on {IMAGE_TOPIC}: record with record/mcap's `frames` input wired"
        )));
    }
    let mut entries = Vec::with_capacity(images.len());
    let mut previous_seq = None;
    for (time_ns, grey) in images {
        // A frame is paired with the header logged for the same capture time.
        let header = time_ns.and_then(|t| headers.remove(&t));
        if let (Some(previous), Some(header)) = (previous_seq, &header) {
            if header.seq <= previous {
                warn!(seq = header.seq, previous, "recorded frames out of order");
            }
        }
        previous_seq = header.as_ref().map(|h| h.seq).or(previous_seq);
        entries.push(Entry {
            image: Image::Pixels(Arc::new(grey)),
            exposure_us: header.as_ref().and_then(|h| h.exposure_us),
            gain_db: header.as_ref().and_then(|h| h.gain_db),
            led_power: header.as_ref().and_then(|h| h.led_power),
            capture_time_ns: header.as_ref().map(|h| h.capture_time_ns).or(time_ns),
        });
    }
    Ok(Recording {
        entries,
        incomplete: truncated,
    })
}

/// A raw image as 8-bit grey: colour to luma, 16-bit to its high byte.
fn raw_to_grey(raw: &RawImage) -> Result<image::GrayImage, String> {
    let (width, height, step) = (raw.width as usize, raw.height as usize, raw.step as usize);
    let bytes_per_pixel = match raw.encoding.as_str() {
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "rgb8" | "bgr8" => 3,
        other => {
            return Err(format!(
                "frames encoded `{other}` cannot be replayed (mono8, mono16, rgb8 or bgr8)"
            ))
        }
    };
    if width == 0
        || height == 0
        || step < width * bytes_per_pixel
        || raw.data.len() < step * (height - 1) + width * bytes_per_pixel
    {
        return Err(format!(
            "a {width}x{height} {} frame with step {step} has {} bytes",
            raw.encoding,
            raw.data.len()
        ));
    }
    let mut grey = Vec::with_capacity(width * height);
    for row in raw.data.chunks(step).take(height) {
        let row = &row[..width * bytes_per_pixel];
        match raw.encoding.as_str() {
            "mono8" | "8UC1" => grey.extend_from_slice(row),
            "mono16" | "16UC1" => grey.extend(row.chunks(2).map(|p| p[1])),
            encoding => grey.extend(row.chunks(3).map(|p| {
                let (r, b) = if encoding == "rgb8" {
                    (p[0], p[2])
                } else {
                    (p[2], p[0])
                };
                // ITU-R BT.601 luma, as image's to_luma8 does.
                ((r as u32 * 299 + p[1] as u32 * 587 + b as u32 * 114 + 500) / 1000) as u8
            })),
        }
    }
    image::GrayImage::from_raw(raw.width, raw.height, grey)
        .ok_or_else(|| "frame size does not match its pixels".to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::messages::Timestamp;
    use foxglove::Encode;
    use std::collections::BTreeMap;

    /// A finished recording of `frames` 4x2 mono8 frames, one chunk each, and the start
    /// offsets of the chunks that hold them.
    fn recording(frames: u64) -> (Vec<u8>, Vec<u64>) {
        let options = mcap::WriteOptions::new().chunk_size(Some(1));
        let mut writer =
            mcap::Writer::with_options(std::io::Cursor::new(Vec::new()), options).unwrap();
        let schema = writer
            .add_schema("foxglove.RawImage", "protobuf", &[])
            .unwrap();
        let channel = writer
            .add_channel(schema, IMAGE_TOPIC, "protobuf", &BTreeMap::new())
            .unwrap();
        for frame in 0..frames {
            let time_ns = 1_000_000 * (frame + 1);
            let image = RawImage {
                timestamp: Some(Timestamp::new(0, time_ns as u32)),
                frame_id: String::new(),
                width: 4,
                height: 2,
                encoding: "mono8".into(),
                step: 4,
                data: vec![frame as u8; 8].into(),
            };
            let mut data = Vec::new();
            image.encode(&mut data).unwrap();
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: frame as u32,
                log_time: time_ns,
                publish_time: time_ns,
            };
            writer.write_to_known_channel(&header, &data).unwrap();
        }
        let summary = writer.finish().unwrap();
        let chunks = summary
            .chunk_indexes
            .iter()
            .filter(|c| !c.message_index_offsets.is_empty())
            .map(|c| c.chunk_start_offset)
            .collect();
        (writer.into_inner().into_inner(), chunks)
    }

    fn frames_of(recording: &Recording) -> Vec<u8> {
        recording
            .entries
            .iter()
            .map(|e| match &e.image {
                Image::Pixels(grey) => grey.as_raw()[0],
                Image::File(_) => panic!("a recording decodes to pixels"),
            })
            .collect()
    }

    #[test]
    fn a_finished_recording_is_complete() {
        let (bytes, chunks) = recording(4);
        assert_eq!(chunks.len(), 4);
        let decoded = decode(Path::new("whole.mcap"), &bytes).unwrap();
        assert_eq!(frames_of(&decoded), vec![0, 1, 2, 3]);
        assert_eq!(decoded.incomplete, None);
    }

    #[test]
    fn a_recording_cut_inside_a_chunk_keeps_the_chunks_before_and_says_so() {
        let (bytes, chunks) = recording(4);
        let cut = &bytes[..chunks[2] as usize + 20];
        let decoded = decode(Path::new("cut.mcap"), cut).unwrap();
        assert_eq!(frames_of(&decoded), vec![0, 1]);
        assert!(decoded.incomplete.is_some());
    }

    #[test]
    fn a_recording_cut_between_records_is_incomplete_too() {
        // A writer killed right after flushing a chunk leaves a file that streams cleanly
        // but has no footer.
        let (bytes, chunks) = recording(4);
        let cut = &bytes[..chunks[3] as usize];
        let decoded = decode(Path::new("cut.mcap"), cut).unwrap();
        assert_eq!(frames_of(&decoded), vec![0, 1, 2]);
        assert_eq!(
            decoded.incomplete.as_deref(),
            Some("no footer or closing magic")
        );
    }
}
