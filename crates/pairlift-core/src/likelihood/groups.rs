//! The likelihood's exact index (issue 17): the knowledge base cut into groups of consecutive
//! annotations of one sequence and one hidden-joint pattern that stay close to the group's
//! first, each with a [`GroupShape`]. A search bounds a group's d_I from below
//! without reading its members and sets it aside when the bound clears the best found so far;
//! what survives is scored exactly, so the result is the exhaustive search's.

use crate::interaction::GroupShape;
use crate::knowledge::KnowledgeBase;
use crate::skeleton::NJ2;

/// A group joins consecutive annotations whose RMS point distance (normalised units) to the
/// group's first stays within this (measured on salsa: docs/performance.md).
pub const GROUP_RADIUS: f64 = 0.08;
/// The most annotations a group holds.
pub const GROUP_SIZE: usize = 64;
/// The likelihood keeps its index only where bounded groups hold at least this share of the
/// annotations: on salsa at 30 fps (5 % of them) the index cost more than it saved, at 120 fps
/// (docs/performance.md) it saved most of a cold search.
pub const MIN_BOUNDED_SHARE: f64 = 0.5;
/// Smaller groups carry no bound (their members are scored directly): the bound costs about
/// two candidates' scoring, so it cannot pay for fewer (docs/performance.md).
pub const MIN_BOUNDED: usize = 4;

/// One group: a range of knowledge-base indices sharing a sequence and a hidden-joint pattern.
#[derive(Clone, Debug)]
pub struct Group {
    /// The first member's index.
    pub start: usize,
    /// One past the last member's index.
    pub end: usize,
    /// The members' hidden-joint pattern (the knowledge base's mask index).
    pub mask: Option<usize>,
    /// The shape the bound reads; `None` for a group under [`MIN_BOUNDED`] (scored directly).
    pub shape: Option<GroupShape>,
}

/// The groups of a knowledge base, in index order, covering it.
#[derive(Clone, Debug, Default)]
pub struct Groups {
    /// The groups.
    pub list: Vec<Group>,
}

fn rms(a: &[glam::DVec2; NJ2], b: &[glam::DVec2; NJ2]) -> f64 {
    let ss: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).length_squared())
        .sum();
    (ss / NJ2 as f64).sqrt()
}

impl Groups {
    /// Cuts `kb` into groups of at most `size` consecutive annotations within `radius` of
    /// their group's first; `None` where bounded groups (of [`MIN_BOUNDED`] or more) would hold
    /// less than `min_share` of the annotations. Shapes are built only for an index that is kept.
    pub fn build(kb: &KnowledgeBase, radius: f64, size: usize, min_share: f64) -> Option<Self> {
        let e = kb.entries();
        let mut ranges = Vec::new();
        let mut start = 0;
        while start < e.len() {
            let lead = &e[start];
            let mut end = start + 1;
            while end < e.len()
                && end - start < size
                && e[end].sequence == lead.sequence
                && e[end].mask == lead.mask
                && rms(&e[end].ic.pts, &lead.ic.pts) <= radius
            {
                end += 1;
            }
            ranges.push(start..end);
            start = end;
        }
        let bounded: usize = ranges
            .iter()
            .filter(|r| r.len() >= MIN_BOUNDED)
            .map(|r| r.len())
            .sum();
        if e.is_empty() || (bounded as f64) < min_share * e.len() as f64 {
            return None;
        }
        let list = ranges
            .into_iter()
            .map(|r| Group {
                start: r.start,
                end: r.end,
                mask: e[r.start].mask,
                shape: (r.len() >= MIN_BOUNDED).then(|| {
                    let members: Vec<_> = e[r].iter().map(|x| (&x.ic, &x.weights)).collect();
                    GroupShape::of(&members)
                }),
            })
            .collect();
        Some(Groups { list })
    }

    /// The number of groups.
    pub fn len(&self) -> usize {
        self.list.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }
}

/// Group indices in increasing order of `lower` (ties by index): the order in which a search
/// visits them, so that the best found falls early and the rest are set aside at once.
pub fn visiting_order(lower: &[f64], order: &mut Vec<u32>) {
    order.clear();
    order.extend(0..lower.len() as u32);
    order.sort_by(|a, b| lower[*a as usize].total_cmp(&lower[*b as usize]));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knowledge::Sequence;
    use crate::synth::{Pixels, render_clip};
    use crate::{demo, view::View};

    #[test]
    fn groups_cover_the_knowledge_base_in_order_within_one_sequence() {
        let pairs = demo::animation(1.0);
        let mut seqs = Vec::new();
        for (i, v) in [View::new(0.3, 1.4), View::new(2.0, 1.2)]
            .into_iter()
            .enumerate()
        {
            let clip = render_clip(&pairs, v, Pixels::default(), 0).unwrap();
            seqs.push(Sequence {
                name: format!("s{i}"),
                frames: clip.frames,
            });
        }
        let kb = KnowledgeBase::new(&seqs).unwrap();
        let g = Groups::build(&kb, 0.08, 8, 0.0).unwrap();
        assert!(
            Groups::build(&kb, 0.08, 8, 1.01).is_none(),
            "no index is kept below its share"
        );
        let mut next = 0;
        for grp in &g.list {
            assert_eq!(grp.start, next);
            assert!(grp.end > grp.start && grp.end - grp.start <= 8);
            let s = kb.entries()[grp.start].sequence;
            assert!(
                kb.entries()[grp.start..grp.end]
                    .iter()
                    .all(|e| e.sequence == s)
            );
            assert_eq!(grp.shape.is_some(), grp.end - grp.start >= MIN_BOUNDED);
            next = grp.end;
        }
        assert_eq!(next, kb.len());
        assert!(
            g.list.iter().any(|x| x.shape.is_some()),
            "a smooth clip forms bounded groups"
        );
        let mut order = Vec::new();
        visiting_order(&[0.3, 0.1, 0.3, 0.0], &mut order);
        assert_eq!(order, [3, 1, 0, 2]);
    }
}
