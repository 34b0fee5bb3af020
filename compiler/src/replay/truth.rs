//! Ground truth for a replay: poses on a topic of the recording (`foxglove.PoseInFrame` in
//! protobuf or JSON, ROS 2 `geometry_msgs/msg/PoseStamped` in CDR), matched to frames by log
//! time, and the paper's summary of the network against them: MAE and R² of x, y, z and φ.

use super::decode::Cdr;
use crate::front::onnx::proto::{Field, Reader};

/// A pose: position and yaw (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub xyz: [f64; 3],
    pub yaw: f64,
}

/// The yaw of a unit quaternion (x, y, z, w) about z.
pub fn yaw_of([x, y, z, w]: [f64; 4]) -> f64 {
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The pose in one truth message of schema `schema` and message encoding `encoding`.
pub fn decode_pose(
    schema: &str,
    encoding: &str,
    data: &[u8],
) -> std::result::Result<Pose, super::decode::MessageError> {
    let pose = match (schema, encoding) {
        ("foxglove.PoseInFrame", "protobuf") => pose_in_frame_protobuf(data),
        ("foxglove.PoseInFrame", "json") => pose_in_frame_json(data),
        ("geometry_msgs/msg/PoseStamped", "cdr") => pose_stamped_cdr(data),
        (s, e) => Err(format!(
            "{s} in {e} encoding is not a pose this reads (foxglove.PoseInFrame in protobuf or json, \
             geometry_msgs/msg/PoseStamped in cdr)"
        )),
    };
    Ok(pose?)
}

fn doubles(buf: &[u8], what: &'static str, n: usize) -> std::result::Result<Vec<f64>, String> {
    let mut out = vec![0.0; n];
    let mut r = Reader::new(buf, what);
    while let Some((k, f)) = r.next().map_err(|e| e.0)? {
        if let (Some(slot), Field::Fixed64(b)) = (out.get_mut((k as usize).wrapping_sub(1)), f) {
            *slot = f64::from_le_bytes(b);
        }
    }
    Ok(out)
}

/// foxglove.PoseInFrame: pose 3 → Pose: position 1 (x 1, y 2, z 3), orientation 2 (x, y, z, w).
/// Protobuf leaves out fields at their defaults (a zero coordinate), but not the pose itself.
fn pose_in_frame_protobuf(data: &[u8]) -> std::result::Result<Pose, String> {
    let (mut xyz, mut q) = ([0.0; 3], [0.0, 0.0, 0.0, 1.0]);
    let mut has_pose = false;
    let mut r = Reader::new(data, "foxglove.PoseInFrame");
    while let Some((k, f)) = r.next().map_err(|e| e.0)? {
        let (3, Field::Bytes(pose)) = (k, f) else { continue };
        has_pose = true;
        let mut p = Reader::new(pose, "foxglove.Pose");
        while let Some((k, f)) = p.next().map_err(|e| e.0)? {
            match (k, f) {
                (1, Field::Bytes(b)) => xyz.copy_from_slice(&doubles(b, "foxglove.Vector3", 3)?),
                (2, Field::Bytes(b)) => q.copy_from_slice(&doubles(b, "foxglove.Quaternion", 4)?),
                _ => {}
            }
        }
    }
    if !has_pose {
        return Err("the message has no pose (field 3)".into());
    }
    Ok(Pose { xyz, yaw: yaw_of(q) })
}

/// Foxglove's JSON encoding writes every field: a missing coordinate is an error, not 0.
fn pose_in_frame_json(data: &[u8]) -> std::result::Result<Pose, String> {
    let v: serde_json::Value = serde_json::from_slice(data).map_err(|e| format!("not JSON: {e}"))?;
    let num = |o: &serde_json::Value, path: &str, k: &str| {
        o.get(k).and_then(serde_json::Value::as_f64).ok_or_else(|| format!("no number at {path}.{k}"))
    };
    let (p, q) = (&v["pose"]["position"], &v["pose"]["orientation"]);
    let (pp, qp) = ("pose.position", "pose.orientation");
    let q = [num(q, qp, "x")?, num(q, qp, "y")?, num(q, qp, "z")?, num(q, qp, "w")?];
    Ok(Pose { xyz: [num(p, pp, "x")?, num(p, pp, "y")?, num(p, pp, "z")?], yaw: yaw_of(q) })
}

/// geometry_msgs/msg/PoseStamped: header, pose (position x, y, z; orientation x, y, z, w: float64).
fn pose_stamped_cdr(data: &[u8]) -> std::result::Result<Pose, String> {
    let mut c = Cdr::new(data)?;
    c.header()?;
    let v: Vec<f64> = (0..7).map(|_| c.f64()).collect::<std::result::Result<_, _>>()?;
    Ok(Pose { xyz: [v[0], v[1], v[2]], yaw: yaw_of([v[3], v[4], v[5], v[6]]) })
}

/// The truth pose nearest in log time to `t`, within `tolerance` ns.
pub fn nearest(truth: &[(u64, Pose)], t: u64, tolerance: u64) -> Option<Pose> {
    let k = truth.partition_point(|p| p.0 < t);
    [k.checked_sub(1), Some(k)]
        .into_iter()
        .flatten()
        .filter_map(|i| truth.get(i))
        .min_by_key(|p| p.0.abs_diff(t))
        .filter(|p| p.0.abs_diff(t) <= tolerance)
        .map(|p| p.1)
}

/// Predicted minus true, φ wrapped to [−π, π].
pub fn error(predicted: Pose, truth: Pose) -> [f64; 4] {
    let d = predicted.yaw - truth.yaw;
    let wrapped =
        d - (2.0 * std::f64::consts::PI) * ((d + std::f64::consts::PI) / (2.0 * std::f64::consts::PI)).floor();
    [predicted.xyz[0] - truth.xyz[0], predicted.xyz[1] - truth.xyz[1], predicted.xyz[2] - truth.xyz[2], wrapped]
}

/// MAE and R² (1 − Σ error² / Σ (truth − mean)²) of x, y, z, φ over the matched frames; an
/// axis's figure is absent where it means nothing: both with no frame matched, R² where the
/// truth is constant on that axis (its variance is zero, or only rounding).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    pub matched: usize,
    pub mae: [Option<f64>; 4],
    pub r2: [Option<f64>; 4],
    /// Why figures are absent, in words.
    pub note: Option<String>,
}

/// The spread below which a truth axis counts as constant: its standard deviation relative to
/// its magnitude (an f64 mean of equal values is off by a few ulps).
const CONSTANT_TRUTH_RELATIVE_SPREAD: f64 = 1e-9;

/// The running sums behind a [`Summary`], one matched frame at a time (memory flat in the
/// recording's length): |error|, error², and the truth's mean and squared spread (Welford's
/// update, exact for equal values).
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    n: usize,
    abs: [f64; 4],
    squared: [f64; 4],
    mean: [f64; 4],
    spread: [f64; 4],
}

impl Accumulator {
    pub fn add(&mut self, predicted: Pose, truth: Pose) {
        self.n += 1;
        let e = error(predicted, truth);
        let t = [truth.xyz[0], truth.xyz[1], truth.xyz[2], truth.yaw];
        for k in 0..4 {
            self.abs[k] += e[k].abs();
            self.squared[k] += e[k] * e[k];
            let delta = t[k] - self.mean[k];
            self.mean[k] += delta / self.n as f64;
            self.spread[k] += delta * (t[k] - self.mean[k]);
        }
    }

    pub fn summary(&self) -> Summary {
        let n = self.n;
        if n == 0 {
            return Summary {
                note: Some("no frame matched a truth message within the tolerance".into()),
                ..Default::default()
            };
        }
        let (mut mae, mut r2) = ([None; 4], [None; 4]);
        let mut constant = Vec::new();
        for k in 0..4 {
            mae[k] = Some(self.abs[k] / n as f64);
            let deviation = (self.spread[k].max(0.0) / n as f64).sqrt();
            if deviation > CONSTANT_TRUTH_RELATIVE_SPREAD * self.mean[k].abs().max(1.0) {
                r2[k] = Some(1.0 - self.squared[k] / self.spread[k]);
            } else {
                constant.push(["x", "y", "z", "phi"][k]);
            }
        }
        let note =
            (!constant.is_empty()).then(|| format!("no R² where the truth is constant: {}", constant.join(", ")));
        Summary { matched: n, mae, r2, note }
    }
}

/// The summary of (predicted, truth) pairs.
pub fn summarize(pairs: &[(Pose, Pose)]) -> Summary {
    let mut acc = Accumulator::default();
    for &(p, t) in pairs {
        acc.add(p, t);
    }
    acc.summary()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_errors_wrap_and_the_summary_is_the_papers() {
        let q = |phi: f64| [0.0, 0.0, (phi / 2.0).sin(), (phi / 2.0).cos()];
        assert!((yaw_of(q(0.7)) - 0.7).abs() < 1e-12);
        let a = Pose { xyz: [0.0; 3], yaw: 3.1 };
        let b = Pose { xyz: [0.0; 3], yaw: -3.1 };
        assert!((error(a, b)[3] - (6.2 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
        let t = |x: f64| Pose { xyz: [x, 0.0, 0.0], yaw: 0.0 };
        let s = summarize(&[(t(1.5), t(1.0)), (t(2.5), t(3.0))]);
        assert_eq!(s.mae[0], Some(0.5));
        assert!((s.r2[0].unwrap() - (1.0 - 0.5 / 2.0)).abs() < 1e-12);
        // y, z and phi are constant: no R² there, and a note says so.
        assert_eq!(&s.r2[1..], &[None; 3]);
        assert!(s.note.as_deref().unwrap().contains("y, z, phi"));
        // Near-constant truth (rounding only) is constant too, not R² = -1e29.
        let c = |x: f64| Pose { xyz: [x, 0.0, 0.0], yaw: 0.0 };
        let near = summarize(&[(c(1.0), c(0.1 + 0.2)), (c(1.0), c(0.3)), (c(2.0), c(0.30000000000000004))]);
        assert_eq!(near.r2[0], None);
        let none = summarize(&[]);
        assert_eq!((none.matched, none.mae, none.r2), (0, [None; 4], [None; 4]));
        assert!(none.note.unwrap().contains("no frame matched"));
        let truth = [(10, t(1.0)), (20, t(2.0))];
        assert_eq!(nearest(&truth, 16, 5), Some(t(2.0)));
        assert_eq!(nearest(&truth, 40, 5), None);
    }
}
