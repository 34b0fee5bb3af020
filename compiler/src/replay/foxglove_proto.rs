//! The replay's Foxglove messages in protobuf encoding: the wire format written field by field,
//! and each schema as the `FileDescriptorSet` an MCAP protobuf schema holds — the files
//! Foxglove ships (`foxglove/RawImage.proto`, `foxglove/PoseInFrame.proto`,
//! `foxglove/FrameTransform.proto` and what they import), with their field numbers and types.

use super::decode::Image;

/// A protobuf message being written: fields appended in order.
#[derive(Default)]
struct Wire(Vec<u8>);

/// Wire types.
const VARINT: u64 = 0;
const FIXED64: u64 = 1;
const LEN: u64 = 2;
const FIXED32: u64 = 5;

impl Wire {
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }

    fn key(&mut self, field: u32, wire: u64) {
        self.varint(u64::from(field) << 3 | wire);
    }

    /// proto3 leaves default values out; so does this writer.
    fn uint(&mut self, field: u32, v: u64) {
        if v != 0 {
            self.key(field, VARINT);
            self.varint(v);
        }
    }

    fn fixed32(&mut self, field: u32, v: u32) {
        if v != 0 {
            self.key(field, FIXED32);
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn double(&mut self, field: u32, v: f64) {
        // -0.0 is not the default: only +0.0 is left out.
        if v.to_bits() != 0 {
            self.key(field, FIXED64);
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn bytes(&mut self, field: u32, b: &[u8]) {
        if !b.is_empty() {
            self.key(field, LEN);
            self.varint(b.len() as u64);
            self.0.extend_from_slice(b);
        }
    }

    /// A sub-message, written even when empty (its presence is information).
    fn message(&mut self, field: u32, m: &Wire) {
        self.key(field, LEN);
        self.varint(m.0.len() as u64);
        self.0.extend_from_slice(&m.0);
    }
}

/// google.protobuf.Timestamp { int64 seconds = 1; int32 nanos = 2; }
fn timestamp(ns: u64) -> Wire {
    let (sec, nsec) = super::write::sec_nsec(ns);
    let mut w = Wire::default();
    w.uint(1, sec);
    w.uint(2, nsec);
    w
}

/// foxglove.Vector3 { double x = 1; double y = 2; double z = 3; }
fn vector3([x, y, z]: [f64; 3]) -> Wire {
    let mut w = Wire::default();
    w.double(1, x);
    w.double(2, y);
    w.double(3, z);
    w
}

/// foxglove.Quaternion { double x = 1; double y = 2; double z = 3; double w = 4; }
fn quaternion([x, y, z, q]: [f64; 4]) -> Wire {
    let mut w = Wire::default();
    w.double(1, x);
    w.double(2, y);
    w.double(3, z);
    w.double(4, q);
    w
}

/// foxglove.RawImage: timestamp 1, frame_id 7, width 2, height 3 (fixed32), encoding 4,
/// step 5 (fixed32), data 6; a mono8 image.
pub fn raw_image(ns: u64, frame_id: &str, img: &Image) -> Vec<u8> {
    let mut w = Wire::default();
    w.message(1, &timestamp(ns));
    w.fixed32(2, img.width);
    w.fixed32(3, img.height);
    w.bytes(4, b"mono8");
    w.fixed32(5, img.width);
    w.bytes(6, &img.pixels);
    w.bytes(7, frame_id.as_bytes());
    w.0
}

/// foxglove.PoseInFrame: timestamp 1, frame_id 2, pose 3 (foxglove.Pose: position 1,
/// orientation 2).
pub fn pose_in_frame(ns: u64, frame_id: &str, position: [f64; 3], orientation: [f64; 4]) -> Vec<u8> {
    let mut pose = Wire::default();
    pose.message(1, &vector3(position));
    pose.message(2, &quaternion(orientation));
    let mut w = Wire::default();
    w.message(1, &timestamp(ns));
    w.bytes(2, frame_id.as_bytes());
    w.message(3, &pose);
    w.0
}

/// foxglove.FrameTransform: timestamp 1, parent_frame_id 2, child_frame_id 3, translation 4,
/// rotation 5.
pub fn frame_transform(ns: u64, parent: &str, child: &str, translation: [f64; 3], rotation: [f64; 4]) -> Vec<u8> {
    let mut w = Wire::default();
    w.message(1, &timestamp(ns));
    w.bytes(2, parent.as_bytes());
    w.bytes(3, child.as_bytes());
    w.message(4, &vector3(translation));
    w.message(5, &quaternion(rotation));
    w.0
}

/// FieldDescriptorProto.Type values used here.
#[derive(Clone, Copy)]
enum Kind {
    Double = 1,
    Int64 = 3,
    Int32 = 5,
    Fixed32 = 7,
    String = 9,
    Message = 11,
    Bytes = 12,
}

/// A field of a schema: name, number, type and, for a message, its full name.
struct FieldDef(&'static str, u32, Kind, &'static str);

/// A `.proto` file of one message: path, package, message name, imports and fields.
struct FileDef {
    path: &'static str,
    package: &'static str,
    message: &'static str,
    imports: &'static [&'static str],
    fields: &'static [FieldDef],
}

const TIMESTAMP_PROTO: FileDef = FileDef {
    path: "google/protobuf/timestamp.proto",
    package: "google.protobuf",
    message: "Timestamp",
    imports: &[],
    fields: &[FieldDef("seconds", 1, Kind::Int64, ""), FieldDef("nanos", 2, Kind::Int32, "")],
};

const VECTOR3_PROTO: FileDef = FileDef {
    path: "foxglove/Vector3.proto",
    package: "foxglove",
    message: "Vector3",
    imports: &[],
    fields: &[
        FieldDef("x", 1, Kind::Double, ""),
        FieldDef("y", 2, Kind::Double, ""),
        FieldDef("z", 3, Kind::Double, ""),
    ],
};

const QUATERNION_PROTO: FileDef = FileDef {
    path: "foxglove/Quaternion.proto",
    package: "foxglove",
    message: "Quaternion",
    imports: &[],
    fields: &[
        FieldDef("x", 1, Kind::Double, ""),
        FieldDef("y", 2, Kind::Double, ""),
        FieldDef("z", 3, Kind::Double, ""),
        FieldDef("w", 4, Kind::Double, ""),
    ],
};

const POSE_PROTO: FileDef = FileDef {
    path: "foxglove/Pose.proto",
    package: "foxglove",
    message: "Pose",
    imports: &["foxglove/Quaternion.proto", "foxglove/Vector3.proto"],
    fields: &[
        FieldDef("position", 1, Kind::Message, ".foxglove.Vector3"),
        FieldDef("orientation", 2, Kind::Message, ".foxglove.Quaternion"),
    ],
};

const POSE_IN_FRAME_PROTO: FileDef = FileDef {
    path: "foxglove/PoseInFrame.proto",
    package: "foxglove",
    message: "PoseInFrame",
    imports: &["foxglove/Pose.proto", "google/protobuf/timestamp.proto"],
    fields: &[
        FieldDef("timestamp", 1, Kind::Message, ".google.protobuf.Timestamp"),
        FieldDef("frame_id", 2, Kind::String, ""),
        FieldDef("pose", 3, Kind::Message, ".foxglove.Pose"),
    ],
};

const FRAME_TRANSFORM_PROTO: FileDef = FileDef {
    path: "foxglove/FrameTransform.proto",
    package: "foxglove",
    message: "FrameTransform",
    imports: &["foxglove/Quaternion.proto", "foxglove/Vector3.proto", "google/protobuf/timestamp.proto"],
    fields: &[
        FieldDef("timestamp", 1, Kind::Message, ".google.protobuf.Timestamp"),
        FieldDef("parent_frame_id", 2, Kind::String, ""),
        FieldDef("child_frame_id", 3, Kind::String, ""),
        FieldDef("translation", 4, Kind::Message, ".foxglove.Vector3"),
        FieldDef("rotation", 5, Kind::Message, ".foxglove.Quaternion"),
    ],
};

const RAW_IMAGE_PROTO: FileDef = FileDef {
    path: "foxglove/RawImage.proto",
    package: "foxglove",
    message: "RawImage",
    imports: &["google/protobuf/timestamp.proto"],
    fields: &[
        FieldDef("timestamp", 1, Kind::Message, ".google.protobuf.Timestamp"),
        FieldDef("frame_id", 7, Kind::String, ""),
        FieldDef("width", 2, Kind::Fixed32, ""),
        FieldDef("height", 3, Kind::Fixed32, ""),
        FieldDef("encoding", 4, Kind::String, ""),
        FieldDef("step", 5, Kind::Fixed32, ""),
        FieldDef("data", 6, Kind::Bytes, ""),
    ],
};

/// google.protobuf.FileDescriptorProto: name 1, package 2, dependency 3, message_type 4,
/// syntax 12; DescriptorProto: name 1, field 2; FieldDescriptorProto: name 1, number 3,
/// label 4 (1: optional), type 5, type_name 6, json_name 10.
fn file_descriptor(f: &FileDef) -> Wire {
    let mut message = Wire::default();
    message.bytes(1, f.message.as_bytes());
    for FieldDef(name, number, kind, type_name) in f.fields {
        let mut field = Wire::default();
        field.bytes(1, name.as_bytes());
        field.uint(3, u64::from(*number));
        field.uint(4, 1);
        field.uint(5, *kind as u64);
        field.bytes(6, type_name.as_bytes());
        field.bytes(10, json_name(name).as_bytes());
        message.message(2, &field);
    }
    let mut file = Wire::default();
    file.bytes(1, f.path.as_bytes());
    file.bytes(2, f.package.as_bytes());
    for import in f.imports {
        file.bytes(3, import.as_bytes());
    }
    file.message(4, &message);
    file.bytes(12, b"proto3");
    file
}

/// protoc's JSON name: lowerCamelCase of the field name.
fn json_name(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    let mut upper = false;
    for c in name.chars() {
        match (c, upper) {
            ('_', _) => upper = true,
            (c, true) => {
                out.extend(c.to_uppercase());
                upper = false;
            }
            (c, false) => out.push(c),
        }
    }
    out
}

/// The MCAP protobuf schema of `name` (a google.protobuf.FileDescriptorSet: the message's file
/// and every file it imports, imports first), or None for a schema not written in protobuf.
pub fn descriptor_set(name: &str) -> Option<Vec<u8>> {
    let files: &[&FileDef] = match name {
        "foxglove.RawImage" => &[&TIMESTAMP_PROTO, &RAW_IMAGE_PROTO],
        "foxglove.PoseInFrame" => {
            &[&QUATERNION_PROTO, &VECTOR3_PROTO, &POSE_PROTO, &TIMESTAMP_PROTO, &POSE_IN_FRAME_PROTO]
        }
        "foxglove.FrameTransform" => &[&QUATERNION_PROTO, &VECTOR3_PROTO, &TIMESTAMP_PROTO, &FRAME_TRANSFORM_PROTO],
        _ => return None,
    };
    let mut set = Wire::default();
    for f in files {
        set.message(1, &file_descriptor(f));
    }
    Some(set.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::front::onnx::proto::{Field, Reader};

    #[test]
    fn json_names_are_lower_camel_case() {
        assert_eq!(json_name("parent_frame_id"), "parentFrameId");
        assert_eq!(json_name("x"), "x");
    }

    /// The fields each descriptor set declares, read back: (message, field, number, type).
    fn declared(set: &[u8]) -> Vec<(String, String, u64, u64)> {
        let text = |f: &Field| match f {
            Field::Bytes(b) => String::from_utf8(b.to_vec()).unwrap(),
            _ => panic!("not a string"),
        };
        let sub = |f: &Field| match f {
            Field::Bytes(b) => b.to_vec(),
            _ => panic!("not a message"),
        };
        let mut out = Vec::new();
        let mut files = Reader::new(set, "set");
        while let Some((1, file)) = files.next().unwrap() {
            let file = sub(&file);
            let mut r = Reader::new(&file, "file");
            while let Some((n, f)) = r.next().unwrap() {
                if n != 4 {
                    continue;
                }
                let message = sub(&f);
                let mut m = Reader::new(&message, "message");
                let mut name = String::new();
                while let Some((n, f)) = m.next().unwrap() {
                    match n {
                        1 => name = text(&f),
                        2 => {
                            let field = sub(&f);
                            let mut fr = Reader::new(&field, "field");
                            let (mut fname, mut number, mut kind) = (String::new(), 0, 0);
                            while let Some((n, f)) = fr.next().unwrap() {
                                match (n, &f) {
                                    (1, _) => fname = text(&f),
                                    (3, Field::Varint(v)) => number = *v,
                                    (5, Field::Varint(v)) => kind = *v,
                                    _ => {}
                                }
                            }
                            out.push((name.clone(), fname, number, kind));
                        }
                        _ => {}
                    }
                }
            }
        }
        out
    }

    #[test]
    fn descriptor_sets_declare_foxgloves_field_numbers() {
        let pose = declared(&descriptor_set("foxglove.PoseInFrame").unwrap());
        assert!(pose.contains(&("PoseInFrame".into(), "pose".into(), 3, 11)));
        assert!(pose.contains(&("Quaternion".into(), "w".into(), 4, 1)));
        assert!(pose.contains(&("Timestamp".into(), "seconds".into(), 1, 3)));
        let image = declared(&descriptor_set("foxglove.RawImage").unwrap());
        assert!(image.contains(&("RawImage".into(), "frame_id".into(), 7, 9)));
        assert!(image.contains(&("RawImage".into(), "step".into(), 5, 7)));
        let tf = declared(&descriptor_set("foxglove.FrameTransform").unwrap());
        assert!(tf.contains(&("FrameTransform".into(), "rotation".into(), 5, 11)));
        assert!(descriptor_set("frontnet.RunResult").is_none());
    }

    #[test]
    fn messages_read_back_with_the_replays_own_decoders() {
        let img = Image { width: 2, height: 1, pixels: vec![7, 9] };
        let (back, header) =
            super::super::decode::decode("foxglove.RawImage", "protobuf", &raw_image(5_000_000_001, "cam", &img))
                .unwrap();
        assert_eq!((back, header.stamp_ns, header.frame_id.as_str()), (img, Some(5_000_000_001), "cam"));
        let (s, c) = (0.3f64.sin(), 0.3f64.cos());
        let pose = pose_in_frame(1, "drone", [1.0, -2.0, 0.5], [0.0, 0.0, s, c]);
        let p = super::super::truth::decode_pose("foxglove.PoseInFrame", "protobuf", &pose).unwrap();
        assert_eq!(p.xyz, [1.0, -2.0, 0.5]);
        assert!((p.yaw - 0.6).abs() < 1e-12);
    }
}
