//! Safe views into the caller's arena: one mutable output region plus read-only inputs, or
//! several disjoint mutable regions. The loader already proved the ranges valid and
//! disjoint; these helpers still return `None` instead of panicking if they were not.

use core::ops::Range;

/// The arena split around one output range.
pub(crate) struct Split<'a> {
    before: &'a [f32],
    pub(crate) out: &'a mut [f32],
    after: &'a [f32],
    after_start: usize,
}

impl<'a> Split<'a> {
    pub(crate) fn new(arena: &'a mut [f32], out: Range<usize>) -> Option<Self> {
        let (before, rest) = arena.split_at_mut_checked(out.start)?;
        let (out_s, after) = rest.split_at_mut_checked(out.end.checked_sub(out.start)?)?;
        Some(Split {
            before,
            out: out_s,
            after,
            after_start: out.end,
        })
    }

    /// A read-only range that lies entirely before or after the output.
    pub(crate) fn read(&self, r: Range<usize>) -> Option<&'a [f32]> {
        if r.end <= self.before.len() {
            self.before.get(r)
        } else if r.start >= self.after_start {
            self.after
                .get(r.start - self.after_start..r.end - self.after_start)
        } else {
            None
        }
    }
}

/// `N` pairwise disjoint mutable ranges of the arena, in the order given.
pub(crate) fn disjoint_mut<'a, const N: usize>(
    arena: &'a mut [f32],
    ranges: [Range<usize>; N],
) -> Option<[&'a mut [f32]; N]> {
    let mut order: [usize; N] = core::array::from_fn(|i| i);
    order.sort_unstable_by_key(|&i| ranges[i].start);
    let mut out: [&'a mut [f32]; N] = core::array::from_fn(|_| Default::default());
    let mut rest = arena;
    let mut base = 0usize;
    for &i in &order {
        let r = &ranges[i];
        let skip = r.start.checked_sub(base)?;
        let len = r.end.checked_sub(r.start)?;
        let (_, tail) = core::mem::take(&mut rest).split_at_mut_checked(skip)?;
        let (mid, tail) = tail.split_at_mut_checked(len)?;
        out[i] = mid;
        rest = tail;
        base = r.end;
    }
    Some(out)
}
