//! Byte ranges of one memory level: what a transfer or a kernel call touches.

use crate::plan::{Addr, Copy3d, Level};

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

impl Ranges {
    /// The first byte of `other` that these ranges do not hold, if any.
    pub fn first_uncovered(&self, other: &Ranges) -> Option<u64> {
        for &(s, e) in &other.spans {
            // The span starting at or before `s` (spans are merged: disjoint, not touching).
            let k = self.spans.partition_point(|span| span.0 <= s);
            match k.checked_sub(1).map(|k| self.spans[k]) {
                Some((_, end)) if end >= e => {}
                Some((_, end)) if end > s => return Some(end),
                _ => return Some(s),
            }
        }
        None
    }

    /// These ranges less `other`'s bytes.
    pub fn subtract(&self, other: &Ranges) -> Ranges {
        let mut out = Vec::with_capacity(self.spans.len());
        for &(s, e) in &self.spans {
            let mut start = s;
            for &(os, oe) in other.spans.iter().filter(|o| o.1 > s && o.0 < e) {
                if os > start {
                    out.push((start, os));
                }
                start = start.max(oe);
            }
            if start < e {
                out.push((start, e));
            }
        }
        Ranges { level: self.level, spans: out }
    }

    /// These ranges and `other`'s, merged.
    pub fn union(&self, other: &Ranges) -> Ranges {
        let level = self.level.or(other.level).unwrap_or(Level::L1);
        Ranges::new(level, self.spans.iter().chain(&other.spans).copied().collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlap_and_cover() {
        let a = Ranges::new(Level::L2, vec![(0, 10), (20, 30), (10, 12)]);
        assert_eq!(a.spans, vec![(0, 12), (20, 30)]);
        let b = Ranges::new(Level::L2, vec![(11, 21)]);
        assert_eq!(a.overlap(&b), Some(11));
        assert_eq!(a.first_uncovered(&b), Some(12));
        assert_eq!(a.first_uncovered(&Ranges::new(Level::L2, vec![(2, 5), (25, 30)])), None);
        assert_eq!(a.first_uncovered(&Ranges::new(Level::L2, vec![(31, 32)])), Some(31));
        assert_eq!(a.overlap(&Ranges::new(Level::L1, vec![(0, 5)])), None);
        assert_eq!(a.union(&b).spans, vec![(0, 30)]);
        assert_eq!(a.subtract(&b).spans, vec![(0, 11), (21, 30)]);
        assert_eq!(a.subtract(&Ranges::new(Level::L2, vec![(0, 40)])).spans, vec![]);
        assert_eq!(
            a.subtract(&Ranges::new(Level::L2, vec![(2, 4), (6, 8)])).spans,
            vec![(0, 2), (4, 6), (8, 12), (20, 30)]
        );
    }
}
