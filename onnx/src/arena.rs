//! Static arena planning: every tensor gets a fixed `f32` offset in one caller-owned buffer.
//!
//! Liveness-based: a buffer lives from the step that writes it to the last step that reads
//! it; buffers whose lifetimes overlap get disjoint ranges, others may share memory. An
//! element-wise op may write over its input when that input dies there (`in_place`).
//! Placement is greedy first-fit in decreasing size order, which is optimal for chains like
//! CNNs (the two largest neighbours end up in a ping-pong pair) and good in general.

/// One buffer to place: `len` `f32` elements alive over steps `first..=last`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    /// Elements.
    pub len: u64,
    /// Step that writes it first (the graph input: 0).
    pub first: usize,
    /// Last step that reads it (the logits: the step count).
    pub last: usize,
}

/// Offsets are multiples of this many elements (64 bytes), so vector loads of every tensor
/// start on a cache line.
pub const ALIGN_ELEMS: u64 = 16;

/// The plan: one offset per request and the arena's length (high-water mark).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    /// Element offset of each request, in request order.
    pub offsets: Vec<u64>,
    /// Arena length in elements.
    pub len: u64,
    /// What giving every buffer its own memory would take (for the report).
    pub unshared_len: u64,
}

fn overlaps(a: &Request, b: &Request) -> bool {
    a.first <= b.last && b.first <= a.last
}

/// Places the requests. Deterministic (ties broken by request order).
pub fn plan(reqs: &[Request]) -> Plan {
    let round = |n: u64| n.div_ceil(ALIGN_ELEMS) * ALIGN_ELEMS;
    let mut order: Vec<usize> = (0..reqs.len()).collect();
    order.sort_by(|&a, &b| reqs[b].len.cmp(&reqs[a].len).then(a.cmp(&b)));
    let mut offsets = vec![0u64; reqs.len()];
    let mut placed: Vec<usize> = Vec::new();
    for &i in &order {
        // Ranges taken by already placed buffers that are alive at the same time.
        let mut taken: Vec<(u64, u64)> = placed
            .iter()
            .filter(|&&j| overlaps(&reqs[i], &reqs[j]))
            .map(|&j| (offsets[j], offsets[j] + round(reqs[j].len)))
            .collect();
        taken.sort();
        let mut at = 0u64;
        for (s, e) in taken {
            if at + round(reqs[i].len) <= s {
                break;
            }
            at = at.max(e);
        }
        offsets[i] = at;
        placed.push(i);
    }
    let len = reqs.iter().zip(&offsets).map(|(r, o)| o + r.len).max().unwrap_or(0);
    let unshared_len = reqs.iter().map(|r| round(r.len)).sum();
    Plan { offsets, len, unshared_len }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_conflicts(reqs: &[Request], p: &Plan) -> bool {
        (0..reqs.len()).all(|i| {
            (0..i).all(|j| {
                !overlaps(&reqs[i], &reqs[j])
                    || p.offsets[i] + reqs[i].len <= p.offsets[j]
                    || p.offsets[j] + reqs[j].len <= p.offsets[i]
            })
        })
    }

    #[test]
    fn a_chain_becomes_ping_pong() {
        // a -> b -> c -> d, each read only by the next step.
        let reqs = [
            Request { len: 1000, first: 0, last: 0 },
            Request { len: 800, first: 0, last: 1 },
            Request { len: 600, first: 1, last: 2 },
            Request { len: 100, first: 2, last: 3 },
        ];
        let p = plan(&reqs);
        assert!(no_conflicts(&reqs, &p));
        // Never more than two live at once: the arena is at most the two largest neighbours.
        assert_eq!(p.len, 1008 + 800);
        assert_eq!(p.unshared_len, 1008 + 800 + 608 + 112);
    }

    #[test]
    fn long_lived_buffers_are_kept_apart() {
        let reqs = [
            Request { len: 64, first: 0, last: 5 },
            Request { len: 64, first: 1, last: 2 },
            Request { len: 64, first: 3, last: 4 },
            Request { len: 64, first: 2, last: 3 },
        ];
        let p = plan(&reqs);
        assert!(no_conflicts(&reqs, &p));
        assert_eq!(p.len, 3 * 64);
    }

    #[test]
    fn randomised_plans_never_conflict() {
        // A small LCG keeps this test deterministic without a dependency.
        let mut s = 12345u64;
        let mut next = |m: u64| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 33) % m
        };
        for _ in 0..200 {
            let n = 1 + next(12) as usize;
            let reqs: Vec<Request> = (0..n)
                .map(|_| {
                    let first = next(10) as usize;
                    Request { len: 1 + next(500), first, last: first + next(5) as usize }
                })
                .collect();
            let p = plan(&reqs);
            assert!(no_conflicts(&reqs, &p), "{reqs:?} -> {p:?}");
            assert!(p.len <= p.unshared_len);
        }
    }
}
