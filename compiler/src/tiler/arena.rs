//! Static placement of activation buffers by lifetime: two tensors may share bytes only if
//! they are never live at the same time. First fit, largest first, names breaking ties:
//! deterministic.

/// A buffer to place: live from layer `first` to layer `last` (inclusive).
#[derive(Clone, Debug)]
pub(super) struct Request {
    pub name: String,
    pub bytes: u32,
    pub first: i64,
    pub last: i64,
}

/// Offsets (4-byte aligned) for every request, in request order, and the arena size.
pub(super) fn place(requests: &[Request]) -> (Vec<u32>, u32) {
    let mut order: Vec<usize> = (0..requests.len()).collect();
    order.sort_by(|&a, &b| {
        requests[b].bytes.cmp(&requests[a].bytes).then_with(|| requests[a].name.cmp(&requests[b].name))
    });
    let mut offsets = vec![0u32; requests.len()];
    let mut placed: Vec<usize> = Vec::new();
    let mut size = 0u32;
    for i in order {
        let r = &requests[i];
        let bytes = r.bytes.div_ceil(4) * 4;
        // Busy ranges of the placed buffers whose lifetimes overlap this one, by start.
        let mut busy: Vec<(u32, u32)> = placed
            .iter()
            .filter(|&&j| requests[j].first <= r.last && r.first <= requests[j].last)
            .map(|&j| (offsets[j], offsets[j] + requests[j].bytes.div_ceil(4) * 4))
            .collect();
        busy.sort();
        let mut at = 0u32;
        for (s, e) in busy {
            if at + bytes <= s {
                break;
            }
            at = at.max(e);
        }
        offsets[i] = at;
        size = size.max(at + bytes);
        placed.push(i);
    }
    (offsets, size)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(name: &str, bytes: u32, first: i64, last: i64) -> Request {
        Request { name: name.into(), bytes, first, last }
    }

    #[test]
    fn buffers_that_never_coexist_share_bytes() {
        // a: 0..1, b: 1..2, c: 2..3 — a and c can share.
        let (off, size) = place(&[req("a", 100, 0, 1), req("b", 50, 1, 2), req("c", 100, 2, 3)]);
        assert_eq!(off[0], off[2]);
        assert!(off[1] >= 100 || off[1] + 52 <= off[0]);
        assert_eq!(size, 152);
    }

    #[test]
    fn overlapping_lifetimes_never_overlap_in_memory() {
        let reqs: Vec<Request> =
            (0..20).map(|i| req(&format!("t{i}"), 10 + (i * 37 % 90) as u32, i % 5, i % 5 + 2)).collect();
        let (off, _) = place(&reqs);
        for a in 0..reqs.len() {
            for b in a + 1..reqs.len() {
                let live = reqs[a].first <= reqs[b].last && reqs[b].first <= reqs[a].last;
                let disjoint = off[a] + reqs[a].bytes <= off[b] || off[b] + reqs[b].bytes <= off[a];
                assert!(!live || disjoint, "{a} and {b} collide");
            }
        }
    }
}
