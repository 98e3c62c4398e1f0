//! A static tree of bounding boxes for "which items may lie within r of this point" queries
//! over a map's lanes and crosswalks.
//!
//! The items' boxes are packed Sort-Tile-Recursive: sorted into vertical slabs by centre x, each
//! slab by centre y, then cut into leaves of [`FANOUT`] items; every level above boxes
//! [`FANOUT`] nodes of the one below. A query descends only into the nodes within reach, and
//! meets each item once: no candidate list to sort and deduplicate, and no hash lookups.

use crate::geometry::{box_gap2, box_union, Point};

/// Children per node, and items per leaf.
const FANOUT: usize = 8;

/// Items' bounding boxes in a packed tree; built once per map.
#[derive(Clone, Debug, Default)]
pub(crate) struct BoxTree {
    /// Item indices in packed order.
    order: Vec<u32>,
    /// The boxes of `order`'s items, in the same order.
    item_boxes: Vec<[f64; 4]>,
    /// `levels[0]` boxes each run of [`FANOUT`] items of `order`; `levels[k]` each run of
    /// [`FANOUT`] nodes of `levels[k - 1]`. The last level has one node (none without items).
    levels: Vec<Vec<[f64; 4]>>,
}

/// Whether the box `b` (`[min x, min y, max x, max y]`) comes within `reach` of `p`. Rounding
/// is monotone, so a box that holds another is within reach whenever the inner one is.
pub(crate) fn box_within(b: &[f64; 4], p: Point, reach: f64) -> bool {
    box_gap2(b, p) <= reach * reach
}

impl BoxTree {
    /// The tree over `boxes`, item `i` being `boxes[i]`.
    pub(crate) fn new(boxes: &[[f64; 4]]) -> Self {
        let centre = |i: u32| {
            let b = &boxes[i as usize];
            (0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]))
        };
        // Empty boxes have a NaN centre; `total_cmp` orders it, so the packing stays
        // deterministic whatever the input.
        let mut order: Vec<u32> = (0..boxes.len() as u32).collect();
        order.sort_by(|a, b| centre(*a).0.total_cmp(&centre(*b).0).then(a.cmp(b)));
        let leaves = boxes.len().div_ceil(FANOUT);
        let slabs = (leaves as f64).sqrt().ceil().max(1.0) as usize;
        let per_slab = leaves.div_ceil(slabs) * FANOUT;
        for slab in order.chunks_mut(per_slab.max(1)) {
            slab.sort_by(|a, b| centre(*a).1.total_cmp(&centre(*b).1).then(a.cmp(b)));
        }
        let item_boxes: Vec<[f64; 4]> = order.iter().map(|i| boxes[*i as usize]).collect();
        let mut levels: Vec<Vec<[f64; 4]>> = Vec::new();
        let mut level: Vec<[f64; 4]> = item_boxes.chunks(FANOUT).map(box_union).collect();
        while !level.is_empty() {
            let next = (level.len() > 1).then(|| level.chunks(FANOUT).map(box_union).collect());
            levels.push(level);
            level = next.unwrap_or_default();
        }
        BoxTree { order, item_boxes, levels }
    }

    /// Calls `visit` once with every item whose box is within `reach` of `p`
    /// ([`box_within`]), with that box, in the tree's order (not the items').
    pub(crate) fn for_each_within(&self, p: Point, reach: f64, mut visit: impl FnMut(u32, &[f64; 4])) {
        if let Some(top) = self.levels.len().checked_sub(1) {
            for node in 0..self.levels[top].len() {
                self.descend(top, node, p, reach, &mut visit);
            }
        }
    }

    fn descend(&self, level: usize, node: usize, p: Point, reach: f64, visit: &mut impl FnMut(u32, &[f64; 4])) {
        if !box_within(&self.levels[level][node], p, reach) {
            return;
        }
        let first = node * FANOUT;
        if level == 0 {
            let last = (first + FANOUT).min(self.order.len());
            for k in first..last {
                if box_within(&self.item_boxes[k], p, reach) {
                    visit(self.order[k], &self.item_boxes[k]);
                }
            }
        } else {
            let last = (first + FANOUT).min(self.levels[level - 1].len());
            for child in first..last {
                self.descend(level - 1, child, p, reach, visit);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::EMPTY_BOX;
    use crate::rng::Rng;

    #[test]
    fn the_tree_finds_the_boxes_a_scan_finds() {
        let mut rng = Rng::new(9);
        for n in [0usize, 1, 7, 8, 9, 64, 65, 300] {
            let boxes: Vec<[f64; 4]> = (0..n)
                .map(|k| match k % 13 {
                    // An empty box (an item without points) and a huge one (a damaged coordinate).
                    5 => EMPTY_BOX,
                    6 => [-1e12, rng.uniform(-50.0, 50.0), 1e12, rng.uniform(50.0, 60.0)],
                    _ => {
                        let (x, y) = (rng.uniform(-400.0, 400.0), rng.uniform(-400.0, 400.0));
                        [x, y, x + rng.uniform(0.0, 80.0), y + rng.uniform(0.0, 30.0)]
                    }
                })
                .collect();
            let tree = BoxTree::new(&boxes);
            for _ in 0..200 {
                let p = Point::new(rng.uniform(-500.0, 500.0), rng.uniform(-500.0, 500.0));
                let reach = rng.uniform(0.0, 60.0);
                let mut got = Vec::new();
                tree.for_each_within(p, reach, |i, b| {
                    assert_eq!(b, &boxes[i as usize], "item {i} comes with its own box");
                    got.push(i)
                });
                got.sort_unstable();
                let want: Vec<u32> = (0..n as u32).filter(|i| box_within(&boxes[*i as usize], p, reach)).collect();
                assert_eq!(got, want, "{n} boxes, query {p:?} reach {reach}");
            }
        }
    }
}
