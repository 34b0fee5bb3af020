//! A recording read as a stream, in bounded memory: an MCAP file's messages pulled record by
//! record (no record or chunk above [`MCAP_RECORD_LIMIT`], chunk and data-section CRCs checked
//! unless told not to), or a folder's images one file at a time. Nothing holds the whole file.

use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::sans_io::LinearReaderOptions;

use super::decode::{SourceHeader, compressed_to_grey, decode, is_image_schema};
use super::frames::{Frame, ImageError};
use super::truth;
use crate::error::{CompileError, Result};

/// The largest MCAP record, and the largest chunk compressed or decompressed, a replay reads
/// (bytes): a length above it is refused before anything is allocated.
pub const MCAP_RECORD_LIMIT: usize = 256 << 20;

/// How an MCAP file is checked as it is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct McapChecks {
    /// Verify each chunk's CRC before its messages are read, and the data section's CRC at its
    /// end (a CRC of 0 means the writer left it out, as the format says).
    pub crcs: bool,
}

impl Default for McapChecks {
    fn default() -> Self {
        McapChecks { crcs: true }
    }
}

/// Runs `read` so that a panic inside the mcap crate becomes an error naming the file (mcap 0.26
/// has overflowed on some corrupt record lengths, found by fuzzing). The panic hook is silenced
/// meanwhile, so nothing but the error is printed.
fn guarded<T>(path: &Path, read: impl FnOnce() -> Result<T>) -> Result<T> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(read));
    std::panic::set_hook(hook);
    result.unwrap_or_else(|_| {
        Err(CompileError::file(
            path.display(),
            "corrupt MCAP: a record's length runs past its data (the mcap reader failed)",
        ))
    })
}

/// An MCAP file's messages in file order, read from `source` as they are needed: the records
/// (those inside chunks too) from mcap's streaming reader, and of them only schemas, channels and
/// messages parsed, each after its length fields are checked against the record (mcap's parser
/// reserves a string's declared length before reading it: a 100-byte record could ask for 4 GiB,
/// which aborts a process under an address-space limit; found by fuzzing).
pub struct Messages<R: Read> {
    path: PathBuf,
    source: R,
    reader: mcap::sans_io::LinearReader,
    channels: mcap::read::ChannelAccumulator<'static>,
    done: bool,
}

impl<R: Read> Messages<R> {
    pub fn new(path: &Path, source: R, checks: McapChecks) -> Self {
        let options = LinearReaderOptions::default()
            .with_record_length_limit(MCAP_RECORD_LIMIT)
            .with_prevalidate_chunk_crcs(checks.crcs)
            .with_validate_data_section_crc(checks.crcs);
        Messages {
            path: path.to_path_buf(),
            source,
            reader: mcap::sans_io::LinearReader::new_with_options(options),
            channels: mcap::read::ChannelAccumulator::default(),
            done: false,
        }
    }

    /// The next message, or why there is none (after which nothing more is read).
    fn next_message(&mut self) -> Option<std::result::Result<mcap::Message<'static>, String>> {
        use mcap::records::{Record, op};
        use mcap::sans_io::LinearReadEvent;
        loop {
            let (opcode, data) = match self.reader.next_event()? {
                Err(e) => return Some(Err(mcap_words(&e))),
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let read = loop {
                        match self.source.read(self.reader.insert(need)) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(e) => return Some(Err(format!("cannot read: {e}"))),
                        }
                    };
                    self.reader.notify_read(read);
                    continue;
                }
                Ok(LinearReadEvent::Record { opcode, data }) => (opcode, data),
            };
            // The data section ends here (its CRC checked by the reader); the summary repeats it.
            if opcode == op::DATA_END {
                return None;
            }
            if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                continue;
            }
            if let Err(e) = lengths_fit(opcode, data) {
                return Some(Err(e));
            }
            let linked = match mcap::parse_record(opcode, data) {
                Err(e) => Err(e),
                Ok(Record::Schema { header, data }) => {
                    self.channels.add_schema(header, std::borrow::Cow::Owned(data.into_owned())).map(|()| None)
                }
                Ok(Record::Channel(channel)) => self.channels.add_channel(channel).map(|()| None),
                Ok(Record::Message { header, data }) => match self.channels.get(header.channel_id) {
                    Some(channel) => Ok(Some(mcap::Message {
                        channel,
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: std::borrow::Cow::Owned(data.into_owned()),
                    })),
                    None => Err(mcap::McapError::UnknownChannel(header.sequence, header.channel_id)),
                },
                Ok(_) => Ok(None),
            };
            match linked {
                Ok(Some(message)) => return Some(Ok(message)),
                Ok(None) => {}
                Err(e) => return Some(Err(mcap_words(&e))),
            }
        }
    }
}

/// The u32-length fields of a schema or channel record (its strings, the schema's data, the
/// channel's metadata map and the strings inside it) fit in the record, as the MCAP
/// specification lays them out.
fn lengths_fit(opcode: u8, body: &[u8]) -> std::result::Result<(), String> {
    let past =
        || format!("corrupt MCAP: a record (opcode {opcode:#04x}) declares a field past its {} bytes", body.len());
    // The u32 length at `at` and where the field it prefixes ends (inside `end`).
    let field = |at: usize, end: usize| -> std::result::Result<usize, String> {
        let n = body.get(at..at + 4).ok_or_else(past)?;
        let n = u32::from_le_bytes([n[0], n[1], n[2], n[3]]) as usize;
        (at + 4).checked_add(n).filter(|&e| e <= end).ok_or_else(past)
    };
    let end = body.len();
    match opcode {
        mcap::records::op::SCHEMA => {
            // id, name, encoding, data
            let mut at = 2;
            for _ in 0..3 {
                at = field(at, end)?;
            }
        }
        mcap::records::op::CHANNEL => {
            // id, schema id, topic, message encoding, metadata (its strings inside it)
            let mut at = field(field(4, end)?, end)?;
            let map_end = field(at, end)?;
            at += 4;
            while at < map_end {
                at = field(at, map_end)?;
            }
        }
        _ => {}
    }
    Ok(())
}

impl<R: Read> Iterator for Messages<R> {
    type Item = Result<mcap::Message<'static>>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let path = self.path.clone();
        let item = match guarded(&path, || Ok(self.next_message())) {
            Err(e) => Some(Err(e)),
            Ok(None) => None,
            Ok(Some(Ok(m))) => Some(Ok(m)),
            Ok(Some(Err(words))) => Some(Err(CompileError::file(path.display(), words))),
        };
        self.done = !matches!(item, Some(Ok(_)));
        item
    }
}

/// An mcap crate error in words, with what to do when it is a CRC.
fn mcap_words(e: &mcap::McapError) -> String {
    let hint = match e {
        mcap::McapError::BadChunkCrc { .. } | mcap::McapError::BadDataCrc { .. } => {
            " (the recording is damaged; --no-crc-check reads it anyway)"
        }
        mcap::McapError::DecompressionError(_) => " (a chunk's data does not decompress: the recording is damaged)",
        mcap::McapError::ChunkTooLarge(_) => " (a chunk larger than the 256 MiB a replay reads, or a damaged length)",
        _ => "",
    };
    format!("MCAP read error: {e}{hint}")
}

/// Opens the MCAP file `path` (a regular file only) as a message stream.
pub fn open_mcap(path: &Path, checks: McapChecks) -> Result<Messages<std::io::BufReader<std::fs::File>>> {
    let file = frontnet_runtime_host::files::open_regular(path).map_err(|e| CompileError::file(path.display(), e))?;
    Ok(Messages::new(path, std::io::BufReader::new(file), checks))
}

/// What one pass over a recording finds before its frames are read: its image topics (topic,
/// schema) in the order their channels appear, and the true poses on `truth`.
pub struct Survey {
    pub image_topics: Vec<(String, String)>,
    /// Messages on each image topic.
    pub messages: std::collections::BTreeMap<String, u64>,
    pub truth: Option<Vec<(u64, truth::Pose)>>,
}

/// Reads every message once (checking every CRC on the way): the image topics and the truth.
pub fn survey<R: Read>(messages: Messages<R>, truth_topic: Option<&str>) -> Result<Survey> {
    let path = messages.path.clone();
    let mut image_topics: Vec<(String, String)> = Vec::new();
    let mut messages_on = std::collections::BTreeMap::new();
    let mut poses = truth_topic.map(|_| Vec::new());
    for m in messages {
        let m = m?;
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        if is_image_schema(schema) {
            if !image_topics.iter().any(|(t, _)| *t == m.channel.topic) {
                image_topics.push((m.channel.topic.clone(), schema.to_string()));
            }
            *messages_on.entry(m.channel.topic.clone()).or_insert(0) += 1;
        }
        if let (Some(topic), Some(poses)) = (truth_topic, poses.as_mut())
            && m.channel.topic == topic
        {
            let pose = truth::decode_pose(schema, &m.channel.message_encoding, &m.data).map_err(|e| {
                CompileError::file(path.display(), format!("truth topic {topic} sequence {}: {e}", m.sequence))
            })?;
            poses.push((m.log_time, pose));
        }
    }
    if let (Some(topic), Some(poses)) = (truth_topic, poses.as_mut()) {
        if poses.is_empty() {
            return Err(CompileError::file(path.display(), format!("no message on the truth topic '{topic}'")));
        }
        poses.sort_by_key(|p| p.0);
    }
    Ok(Survey { image_topics, messages: messages_on, truth: poses })
}

/// The image topic to replay: `topic` if the recording has it, else its only one.
pub fn choose_topic(path: &Path, topics: &[(String, String)], topic: Option<&str>) -> Result<String> {
    let bad = |m: String| CompileError::file(path.display(), m);
    let listed = || topics.iter().map(|(t, s)| format!("{t} ({s})")).collect::<Vec<_>>().join(", ");
    match topic {
        Some(t) if topics.iter().any(|(x, _)| x == t) => Ok(t.to_string()),
        Some(t) => Err(bad(format!("no image topic '{t}' (image topics: {})", listed()))),
        None => match topics {
            [(t, _)] => Ok(t.clone()),
            [] => Err(bad("no image topic (foxglove.RawImage, foxglove.CompressedImage, sensor_msgs/msg/Image, \
                 sensor_msgs/msg/CompressedImage)"
                .into())),
            _ => Err(bad(format!("several image topics, choose one with --topic: {}", listed()))),
        },
    }
}

/// The frames of one topic of an MCAP stream, decoded one at a time.
pub fn mcap_frames<R: Read>(messages: Messages<R>, topic: String) -> impl Iterator<Item = Result<Frame>> {
    messages.filter_map(move |m| {
        let m = match m {
            Ok(m) => m,
            Err(e) => return Some(Err(e)),
        };
        if m.channel.topic != topic {
            return None;
        }
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        let (image, header) = match decode(schema, &m.channel.message_encoding, &m.data) {
            Ok((image, header)) => (Ok(image), header),
            Err(why) => (Err(ImageError(why.into())), SourceHeader::default()),
        };
        Some(Ok(Frame {
            topic: topic.clone(),
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            header,
            image,
        }))
    })
}

/// Nanoseconds between a folder's frames.
const FOLDER_FRAME_NS: u64 = 33_333_333;

/// The PGM and PNG files of a folder, in file-name order (listed once; read later, one by one).
pub fn folder_images(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| CompileError::file(dir.display(), format!("cannot read: {e}")))?;
    // An entry the folder cannot list is an error, not a frame silently left out.
    let paths = entries
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<Vec<PathBuf>>>()
        .map_err(|e| CompileError::file(dir.display(), format!("cannot read: {e}")))?;
    let mut files: Vec<PathBuf> = paths
        .into_iter()
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "pgm" | "png"))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(CompileError::file(dir.display(), "no .pgm or .png images"));
    }
    Ok(files)
}

/// The frames of a folder's images, 30 a second from time 0. A file that is not a regular file
/// (a FIFO named `*.pgm`), or is larger than an image may be, is a frame that does not decode.
pub fn folder_frames(files: Vec<PathBuf>) -> impl Iterator<Item = Result<Frame>> {
    files.into_iter().enumerate().map(|(k, file)| {
        use frontnet_runtime_host::files::{IMAGE_FILE_LIMIT, read_regular};
        let is_png = file.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("png"));
        let image = read_regular(&file, IMAGE_FILE_LIMIT)
            .map_err(String::from)
            .and_then(|bytes| {
                if is_png {
                    compressed_to_grey("png", &bytes).map_err(String::from)
                } else {
                    super::frames::pgm(&bytes)
                }
            })
            .map_err(ImageError);
        let t = k as u64 * FOLDER_FRAME_NS;
        let name = file.file_name().and_then(|n| n.to_str()).unwrap_or("").to_string();
        Ok(Frame {
            topic: name,
            sequence: k as u32,
            log_time: t,
            publish_time: t,
            header: SourceHeader::default(),
            image,
        })
    })
}
