//! Simulated L1/L2/L3 byte arrays and the byte ranges transfers and kernels touch.

use frontnet_ir::plan::{Addr, Copy3d, Level};

/// Sorted, merged `[start, end)` byte ranges of one level.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Ranges {
    pub level: Option<Level>,
    pub spans: Vec<(u64, u64)>,
}

impl Ranges {
    pub fn of_copy(addr: Addr, c: &Copy3d, src_side: bool) -> Ranges {
        let (s1, s2) = if src_side { (c.src_stride1, c.src_stride2) } else { (c.dst_stride1, c.dst_stride2) };
        let mut spans = Vec::with_capacity(c.runs() as usize);
        for j in 0..c.n2 as u64 {
            for i in 0..c.n1 as u64 {
                let start = addr.offset as u64 + j * s2 as u64 + i * s1 as u64;
                spans.push((start, start + c.len as u64));
            }
        }
        Ranges::new(addr.level, spans)
    }

    pub fn new(level: Level, mut spans: Vec<(u64, u64)>) -> Ranges {
        spans.retain(|s| s.1 > s.0);
        spans.sort_unstable();
        let mut merged: Vec<(u64, u64)> = Vec::with_capacity(spans.len());
        for s in spans {
            match merged.last_mut() {
                Some(last) if s.0 <= last.1 => last.1 = last.1.max(s.1),
                _ => merged.push(s),
            }
        }
        Ranges { level: Some(level), spans: merged }
    }

    /// The first byte both touch, if any.
    pub fn overlap(&self, other: &Ranges) -> Option<u64> {
        if self.level != other.level {
            return None;
        }
        let (mut i, mut j) = (0, 0);
        while i < self.spans.len() && j < other.spans.len() {
            let (a, b) = (self.spans[i], other.spans[j]);
            if a.0 < b.1 && b.0 < a.1 {
                return Some(a.0.max(b.0));
            }
            if a.1 <= b.1 { i += 1 } else { j += 1 }
        }
        None
    }

    pub fn end(&self) -> u64 {
        self.spans.last().map_or(0, |s| s.1)
    }
}

/// The three memories.
pub struct Memories {
    pub l1: Vec<u8>,
    pub l2: Vec<u8>,
    pub l3: Vec<u8>,
}

impl Memories {
    pub fn level(&self, l: Level) -> &[u8] {
        match l {
            Level::L1 => &self.l1,
            Level::L2 => &self.l2,
            Level::L3 => &self.l3,
        }
    }

    pub fn level_mut(&mut self, l: Level) -> &mut Vec<u8> {
        match l {
            Level::L1 => &mut self.l1,
            Level::L2 => &mut self.l2,
            Level::L3 => &mut self.l3,
        }
    }
}
