//! The replay's output recording: messages of the Foxglove types Foxglove's panels read
//! (`foxglove.RawImage`, `foxglove.PoseInFrame`, `foxglove.FrameTransform`) in JSON with JSON
//! Schemas or in protobuf with Foxglove's own `.proto` schemas, and frontnet's own in JSON;
//! chunked and zstd-compressed by the `mcap` crate.

use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};

use base64::Engine;
use serde_json::{Value, json};

use super::decode::Image;
use super::foxglove_proto;

/// How the Foxglove-typed channels are encoded (frontnet's own are JSON either way).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Encoding {
    /// JSON with JSON Schemas: readable as text, images in base64.
    #[default]
    Json,
    /// Protobuf with Foxglove's schemas as `FileDescriptorSet`s: images as raw bytes.
    Protobuf,
}

/// A pose in a frame of reference: x, y, z (m) and the yaw φ (rad) about z.
pub struct Pose<'a> {
    pub stamp: u64,
    pub frame_id: &'a str,
    pub xyz: [f64; 3],
    pub yaw: f64,
}

pub const INPUT_TOPIC: &str = "/frontnet/input";
pub const POSE_TOPIC: &str = "/frontnet/pose";
pub const OUTPUT_TOPIC: &str = "/frontnet/output";
pub const PROFILE_TOPIC: &str = "/frontnet/profile";
pub const TF_TOPIC: &str = "/tf";
pub const ERROR_TOPIC: &str = "/frontnet/error";
pub const FLOAT_POSE_TOPIC: &str = "/frontnet/float/pose";
pub const FLOAT_TOPIC: &str = "/frontnet/float";
pub const TRUTH_POSE_TOPIC: &str = "/frontnet/truth/pose";

fn time_schema() -> Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}})
}

fn vector3() -> Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn quaternion() -> Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}})
}

/// (topic, schema name, JSON Schema) of every channel.
fn channels() -> Vec<(&'static str, &'static str, Value)> {
    let pose_schema = json!({"title": "foxglove.PoseInFrame", "type": "object", "properties": {
        "timestamp": time_schema(), "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {"position": vector3(), "orientation": quaternion()}}}});
    vec![
        (
            INPUT_TOPIC,
            "foxglove.RawImage",
            json!({"title": "foxglove.RawImage", "type": "object", "properties": {
                "timestamp": time_schema(), "frame_id": {"type": "string"}, "width": {"type": "integer"},
                "height": {"type": "integer"}, "encoding": {"type": "string"}, "step": {"type": "integer"},
                "data": {"type": "string", "contentEncoding": "base64"}}}),
        ),
        (POSE_TOPIC, "foxglove.PoseInFrame", pose_schema.clone()),
        (TRUTH_POSE_TOPIC, "foxglove.PoseInFrame", pose_schema.clone()),
        (FLOAT_POSE_TOPIC, "foxglove.PoseInFrame", pose_schema),
        (
            FLOAT_TOPIC,
            "frontnet.FloatComparison",
            json!({"title": "frontnet.FloatComparison",
                "description": "the float model's output on the same frame, and the deployed network's output minus it",
                "type": "object", "properties": {"timestamp": time_schema(), "model": {"type": "string"},
                "output": {"type": "array", "items": {"type": "number"}},
                "difference": {"type": "array", "items": {"type": "number"}},
                "abs_difference": {"type": "array", "items": {"type": "number"}}}}),
        ),
        (
            TF_TOPIC,
            "foxglove.FrameTransform",
            json!({"title": "foxglove.FrameTransform", "type": "object", "properties": {
                "timestamp": time_schema(), "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
                "translation": vector3(), "rotation": quaternion()}}),
        ),
        (
            OUTPUT_TOPIC,
            "frontnet.RunResult",
            json!({"title": "frontnet.RunResult", "description": "frontnet-compile run's JSON contract for one frame",
                "type": "object", "properties": {"model": {"type": "string"},
                "output_int": {"type": "array", "items": {"type": "integer"}},
                "output": {"type": "array", "items": {"type": "number"}},
                "layers": {"type": "array", "items": {"type": "object", "properties": {
                    "name": {"type": "string"}, "shape": {"type": "array", "items": {"type": "integer"}},
                    "byte_sum": {"type": "integer"}}}}}}),
        ),
        (
            ERROR_TOPIC,
            "frontnet.PoseError",
            json!({"title": "frontnet.PoseError", "description": "predicted minus true x, y, z (m) and phi (rad, wrapped)",
                "type": "object", "properties": {"timestamp": time_schema(),
                "error": {"type": "array", "items": {"type": "number"}},
                "abs_error": {"type": "array", "items": {"type": "number"}},
                "truth": {"type": "array", "items": {"type": "number"}}}}),
        ),
        (
            PROFILE_TOPIC,
            "frontnet.LayerProfile",
            json!({"title": "frontnet.LayerProfile", "description": "the cost estimate for the target, per layer",
                "type": "object", "properties": {"target": {"type": "string"}, "cycles": {"type": "number"},
                "latency_ms": {"type": "number"}, "energy_uj": {"type": "number"},
                "layers": {"type": "array", "items": {"type": "object", "properties": {"name": {"type": "string"},
                    "cycles": {"type": "number"}, "latency_ms": {"type": "number"}, "energy_uj": {"type": "number"}}}}}}),
        ),
    ]
}

/// Nanoseconds as (seconds, nanoseconds), the split of Foxglove's time in both encodings.
pub(crate) fn sec_nsec(ns: u64) -> (u64, u64) {
    (ns / 1_000_000_000, ns % 1_000_000_000)
}

pub fn timestamp(ns: u64) -> Value {
    let (sec, nsec) = sec_nsec(ns);
    json!({"sec": sec, "nsec": nsec})
}

/// The frame as the network saw it, as JSON bytes. Written directly: the base64 text needs no
/// escaping, and a frame is most of the recording.
fn raw_image(ns: u64, frame_id: &str, img: &Image) -> Vec<u8> {
    let head = json!({"timestamp": timestamp(ns), "frame_id": frame_id, "width": img.width, "height": img.height,
        "encoding": "mono8", "step": img.width});
    let mut text = head.to_string();
    text.pop(); // the closing brace
    text.push_str(",\"data\":\"");
    base64::engine::general_purpose::STANDARD.encode_string(&img.pixels, &mut text);
    text.push_str("\"}");
    text.into_bytes()
}

/// A yaw `phi` about z as a unit quaternion (x, y, z, w).
fn yaw_quaternion(phi: f64) -> [f64; 4] {
    [0.0, 0.0, (phi / 2.0).sin(), (phi / 2.0).cos()]
}

fn vector_json([x, y, z]: [f64; 3]) -> Value {
    json!({"x": x, "y": y, "z": z})
}

fn quaternion_json([x, y, z, w]: [f64; 4]) -> Value {
    json!({"x": x, "y": y, "z": z, "w": w})
}

/// Messages to write, channel by channel, and the file's metadata. A channel is declared by
/// its first message, so none is empty (no `/frontnet/error` without a truth, no pose topics for
/// a network of another output).
pub struct Recording<W: Write + Seek> {
    writer: mcap::Writer<BufWriter<W>>,
    encoding: Encoding,
    ids: BTreeMap<&'static str, u16>,
    schemas: BTreeMap<&'static str, u16>,
    sequence: u32,
}

impl<W: Write + Seek> Recording<W> {
    pub(crate) fn new(out: W, encoding: Encoding) -> Result<Self, String> {
        let mcap_err = |e: mcap::McapError| format!("writing MCAP: {e}");
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // zstd level 1: a replay compresses as fast as it infers (level 3 took a third of it).
            .compression_level(1)
            .profile("")
            .library(format!("frontnet-compile {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(out))
            .map_err(mcap_err)?;
        Ok(Recording { writer, encoding, ids: BTreeMap::new(), schemas: BTreeMap::new(), sequence: 0 })
    }

    /// The channel of `topic`, declared (with its schema, once per schema) on first use.
    fn channel(&mut self, topic: &'static str) -> Result<u16, String> {
        if let Some(&id) = self.ids.get(topic) {
            return Ok(id);
        }
        let mcap_err = |e: mcap::McapError| format!("writing MCAP: {e}");
        let (_, name, schema) =
            channels().into_iter().find(|(t, _, _)| *t == topic).ok_or_else(|| format!("no channel {topic}"))?;
        let protobuf = self.protobuf(name);
        let schema_id = match self.schemas.get(name) {
            Some(&id) => id,
            None => {
                let id = match &protobuf {
                    Some(set) => self.writer.add_schema(name, "protobuf", set),
                    None => self.writer.add_schema(name, "jsonschema", schema.to_string().as_bytes()),
                }
                .map_err(mcap_err)?;
                self.schemas.insert(name, id);
                id
            }
        };
        let encoding = if protobuf.is_some() { "protobuf" } else { "json" };
        let id = self.writer.add_channel(schema_id, topic, encoding, &BTreeMap::new()).map_err(mcap_err)?;
        self.ids.insert(topic, id);
        Ok(id)
    }

    /// The protobuf schema of `name` when this recording writes it in protobuf.
    fn protobuf(&self, name: &str) -> Option<Vec<u8>> {
        match self.encoding {
            Encoding::Json => None,
            Encoding::Protobuf => foxglove_proto::descriptor_set(name),
        }
    }

    /// The frame as the network saw it (mono8), taken at `stamp` in `frame_id`.
    pub(crate) fn image(&mut self, log_time: u64, stamp: u64, frame_id: &str, img: &Image) -> Result<(), String> {
        let message = match self.encoding {
            Encoding::Json => raw_image(stamp, frame_id, img),
            Encoding::Protobuf => foxglove_proto::raw_image(stamp, frame_id, img),
        };
        self.write_bytes(INPUT_TOPIC, log_time, &message)
    }

    /// A `foxglove.PoseInFrame` on `topic`.
    pub(crate) fn pose(&mut self, topic: &'static str, log_time: u64, p: &Pose) -> Result<(), String> {
        let q = yaw_quaternion(p.yaw);
        let message = match self.encoding {
            Encoding::Json => json!({"timestamp": timestamp(p.stamp), "frame_id": p.frame_id,
                "pose": {"position": vector_json(p.xyz), "orientation": quaternion_json(q)}})
            .to_string()
            .into_bytes(),
            Encoding::Protobuf => foxglove_proto::pose_in_frame(p.stamp, p.frame_id, p.xyz, q),
        };
        self.write_bytes(topic, log_time, &message)
    }

    /// A `foxglove.FrameTransform` on /tf: the pose `p` as the frame `child` in `p.frame_id`.
    pub(crate) fn transform(&mut self, log_time: u64, p: &Pose, child: &str) -> Result<(), String> {
        let q = yaw_quaternion(p.yaw);
        let message = match self.encoding {
            Encoding::Json => json!({"timestamp": timestamp(p.stamp), "parent_frame_id": p.frame_id,
                "child_frame_id": child, "translation": vector_json(p.xyz), "rotation": quaternion_json(q)})
            .to_string()
            .into_bytes(),
            Encoding::Protobuf => foxglove_proto::frame_transform(p.stamp, p.frame_id, child, p.xyz, q),
        };
        self.write_bytes(TF_TOPIC, log_time, &message)
    }

    /// A file attached whole (the plan, the report), at `log_time`.
    pub(crate) fn attach(&mut self, name: &str, media_type: &str, log_time: u64, data: &[u8]) -> Result<(), String> {
        let attachment = mcap::Attachment {
            log_time,
            create_time: log_time,
            name: name.into(),
            media_type: media_type.into(),
            data: std::borrow::Cow::Borrowed(data),
        };
        self.writer.attach(&attachment).map_err(|e| format!("writing MCAP: {e}"))
    }

    pub(crate) fn write(&mut self, topic: &'static str, log_time: u64, message: &Value) -> Result<(), String> {
        self.write_bytes(topic, log_time, message.to_string().as_bytes())
    }

    /// A message already encoded in its channel's encoding.
    pub(crate) fn write_bytes(&mut self, topic: &'static str, log_time: u64, message: &[u8]) -> Result<(), String> {
        let channel_id = self.channel(topic)?;
        let header =
            mcap::records::MessageHeader { channel_id, sequence: self.sequence, log_time, publish_time: log_time };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, message).map_err(|e| format!("writing MCAP: {e}"))
    }

    pub(crate) fn finish(mut self, metadata: BTreeMap<String, String>) -> Result<(), String> {
        let err = |e: mcap::McapError| format!("writing MCAP: {e}");
        self.writer.write_metadata(&mcap::records::Metadata { name: "frontnet".into(), metadata }).map_err(err)?;
        self.writer.finish().map_err(err)?;
        Ok(())
    }
}
