//! `frontnet-compile uart-decode`: the AI-deck application's pose messages from a captured UART
//! byte stream. Two forms, told apart by their header's last byte:
//! - v2, 24 bytes: `90 19 08 32`, u32 timestamp (µs), f32 x, y, z (m), φ (rad);
//! - v1, 20 bytes: `90 19 08 31`, f32 x, y, z, φ.
//!
//! All little endian. Bytes before a header (garbage) are skipped and counted. A header found
//! inside a message's body means that message was cut short (a reset, a lost byte): it is counted
//! as cut and decoding resumes at the new header, so no pose is made of two messages' bytes. A
//! message running past the end of the stream is counted as truncated. (A real body that happens
//! to hold the four header bytes is read as cut: 1 in 2^31 per body offset for random floats.)

use serde::Serialize;

const HEADER: [u8; 3] = [0x90, 0x19, 0x08];
const V1: u8 = 0x31;
const V2: u8 = 0x32;

/// One decoded message.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pose {
    /// Its offset in the stream.
    pub offset: usize,
    /// 1 or 2.
    pub version: u8,
    /// µs (v2 only).
    pub timestamp_us: Option<u32>,
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub phi: f32,
}

/// What a stream held.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Decoded {
    pub poses: Vec<Pose>,
    /// Bytes that belong to no message.
    pub skipped_bytes: usize,
    /// Messages whose header was found but whose body the stream does not hold.
    pub truncated: usize,
    /// Messages cut short by the next message's header.
    pub cut: usize,
}

/// The version byte of a complete header at the start of `b`.
fn header_at(b: &[u8]) -> Option<u8> {
    match b {
        [0x90, 0x19, 0x08, v, ..] if *v == V1 || *v == V2 => Some(*v),
        _ => None,
    }
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Decodes a whole stream.
pub fn decode(bytes: &[u8]) -> Decoded {
    let mut out = Decoded::default();
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        let version = match header_at(rest) {
            Some(v) => v,
            // A header cut by the end of the stream.
            _ if rest.len() < 4 && HEADER.starts_with(rest) => {
                out.truncated += 1;
                break;
            }
            _ => {
                out.skipped_bytes += 1;
                at += 1;
                continue;
            }
        };
        let len = if version == V2 { 24 } else { 20 };
        // The next header inside this message's span: this one was cut short there.
        if let Some(next) = (HEADER.len() + 1..len.min(rest.len())).find(|&k| header_at(&rest[k..]).is_some()) {
            out.cut += 1;
            at += next;
            continue;
        }
        if rest.len() < len {
            out.truncated += 1;
            break;
        }
        let (timestamp_us, body) =
            if version == V2 { (Some(u32::from_le_bytes([rest[4], rest[5], rest[6], rest[7]])), 8) } else { (None, 4) };
        out.poses.push(Pose {
            offset: at,
            version: version - V1 + 1,
            timestamp_us,
            x: f32_at(rest, body),
            y: f32_at(rest, body + 4),
            z: f32_at(rest, body + 8),
            phi: f32_at(rest, body + 12),
        });
        at += len;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v2(t: u32, pose: [f32; 4]) -> Vec<u8> {
        let mut m = vec![0x90, 0x19, 0x08, 0x32];
        m.extend_from_slice(&t.to_le_bytes());
        pose.iter().for_each(|v| m.extend_from_slice(&v.to_le_bytes()));
        m
    }

    #[test]
    fn resynchronises_after_garbage_and_counts_a_truncated_tail() {
        let mut s = b"boot log\n".to_vec();
        s.extend(v2(100, [1.0, -2.0, 0.5, 3.25]));
        s.extend([0x90, 0x19]); // garbage that looks like the start of a header
        s.extend(v2(200, [0.0, 0.0, 0.0, -1.0]));
        s.extend(&v2(250, [9.0; 4])[..13]); // a message cut by a reset: its 13 bytes are dropped
        let mut v1 = vec![0x90, 0x19, 0x08, 0x31];
        [4.0f32, 5.0, 6.0, 7.0].iter().for_each(|v| v1.extend_from_slice(&v.to_le_bytes()));
        s.extend(&v1);
        s.extend(&v2(300, [1.0; 4])[..10]);
        let d = decode(&s);
        assert_eq!(d.poses.len(), 3);
        assert_eq!((d.poses[0].timestamp_us, d.poses[0].y, d.poses[0].phi), (Some(100), -2.0, 3.25));
        assert_eq!((d.poses[1].timestamp_us, d.poses[1].phi), (Some(200), -1.0));
        assert_eq!((d.poses[2].version, d.poses[2].timestamp_us, d.poses[2].z), (1, None, 6.0));
        assert_eq!(d.skipped_bytes, 9 + 2);
        assert_eq!((d.truncated, d.cut), (1, 1));
    }

    #[test]
    fn bare_headers_are_cut_messages_not_poses() {
        let headers: Vec<u8> = [0x90, 0x19, 0x08, 0x32].repeat(1000);
        let d = decode(&headers);
        assert!(d.poses.is_empty(), "{} poses from bare headers", d.poses.len());
        assert_eq!((d.cut, d.truncated), (999, 1));
    }

    #[test]
    fn an_empty_stream_holds_nothing() {
        assert_eq!(decode(&[]), Decoded::default());
        assert_eq!(decode(&[0x90, 0x19, 0x08]).truncated, 1);
    }
}
