//! The agents of every frame of a scene laid out in columns (a struct of arrays), for the queries
//! that visit every row of a frame in the closed loop: the collision search and an observation's
//! choice of the nearest agents.
//!
//! A frame's [`AgentState`] rows are 72 bytes each; those queries only need the centre, a size
//! bound and the track, 28 bytes, read contiguously. Tracks are numbered densely (in the order
//! of their ids), so per-track bookkeeping is an array index instead of a search. The columns
//! are derived from the frames and built once per scene, on first use ([`crate::Scene::agent_columns`]).

use crate::model::{AgentState, Frame};

/// The agents of every frame of one scene, by column; row `r` of frame `t` is
/// `frames[t].agents[r]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AgentColumns {
    /// Where each frame's rows start; one more entry than frames.
    starts: Vec<usize>,
    x: Vec<f64>,
    y: Vec<f64>,
    half_sides: Vec<f64>,
    track: Vec<u32>,
    /// The track ids, ascending: dense track `k` is `track_ids[k]`.
    track_ids: Vec<u64>,
}

/// One frame's rows of [`AgentColumns`].
#[derive(Clone, Copy, Debug)]
pub struct FrameColumns<'a> {
    /// Centroid x, m.
    pub x: &'a [f64],
    /// Centroid y, m.
    pub y: &'a [f64],
    /// Half the sum of the box's sides, `0.5·(|length| + |width|)`, m: at least its
    /// half-diagonal, a bound for range tests that needs no square root.
    pub half_sides: &'a [f64],
    /// Dense track index (see [`AgentColumns::track_id`]).
    pub track: &'a [u32],
}

impl FrameColumns<'_> {
    /// Rows in the frame.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the frame has no agents.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

impl AgentColumns {
    /// The columns of the frames whose agents are `frames` (each item one frame's rows).
    pub fn new<'a, I>(frames: I) -> Self
    where
        I: IntoIterator<Item = &'a [AgentState]>,
        I::IntoIter: Clone,
    {
        let frames = frames.into_iter();
        let rows: usize = frames.clone().map(<[AgentState]>::len).sum();
        let mut track_ids: Vec<u64> = frames.clone().flatten().map(|a| a.track_id).collect();
        track_ids.sort_unstable();
        track_ids.dedup();
        let mut c = AgentColumns {
            starts: vec![0],
            x: Vec::with_capacity(rows),
            y: Vec::with_capacity(rows),
            half_sides: Vec::with_capacity(rows),
            track: Vec::with_capacity(rows),
            track_ids,
        };
        for f in frames {
            for a in f {
                c.x.push(a.centroid.x);
                c.y.push(a.centroid.y);
                c.half_sides.push(half_sides(a));
                let dense = c.track_ids.binary_search(&a.track_id).expect("every track id was collected");
                c.track.push(dense as u32);
            }
            c.starts.push(c.x.len());
        }
        c
    }

    /// Frames covered.
    pub fn frames(&self) -> usize {
        self.starts.len().saturating_sub(1)
    }

    /// The rows of frame `t`.
    pub fn frame(&self, t: usize) -> FrameColumns<'_> {
        let r = self.starts[t]..self.starts[t + 1];
        FrameColumns {
            x: &self.x[r.clone()],
            y: &self.y[r.clone()],
            half_sides: &self.half_sides[r.clone()],
            track: &self.track[r],
        }
    }

    /// Writes `a` over row `r` of frame `t`: the same track, moved (one agent of a closed loop
    /// that left its log). Panics on a row of another track.
    pub fn set_row(&mut self, t: usize, r: usize, a: &AgentState) {
        let i = self.starts[t] + r;
        assert!(i < self.starts[t + 1], "frame {t} has no row {r}");
        assert_eq!(self.track_ids[self.track[i] as usize], a.track_id, "frame {t}: row of another track");
        self.x[i] = a.centroid.x;
        self.y[i] = a.centroid.y;
        self.half_sides[i] = half_sides(a);
    }

    /// Distinct tracks in the scene.
    pub fn tracks(&self) -> usize {
        self.track_ids.len()
    }

    /// The track id of dense track `k`; dense order is id order.
    pub fn track_id(&self, k: u32) -> u64 {
        self.track_ids[k as usize]
    }
}

/// `0.5·(|length| + |width|)` of an agent's box, as [`FrameColumns::half_sides`] holds it.
#[inline]
pub fn half_sides(a: &AgentState) -> f64 {
    0.5 * (a.extent.length_m.abs() + a.extent.width_m.abs())
}

/// A scene's [`AgentColumns`], built on first use ([`crate::model::Derived`]: not serialised,
/// not compared, and a clone starts empty, so a clone that is then edited never carries columns
/// of the frames it had before).
pub type ColumnsCache = crate::model::Derived<AgentColumns>;

impl ColumnsCache {
    /// The columns of `frames`, built now if they were not yet.
    pub fn get(&self, frames: &[Frame]) -> &AgentColumns {
        self.get_or_init(|| AgentColumns::new(frames.iter().map(|f| f.agents.as_slice())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generated::Split;
    use crate::SceneSet;

    #[test]
    fn columns_hold_every_row_of_every_frame() {
        let scene = SceneSet::generated(Split::Heldout, Some(1)).load_all().unwrap().remove(0);
        let c = scene.agent_columns();
        assert_eq!(c.frames(), scene.frames.len());
        let mut ids: Vec<u64> = Vec::new();
        for (t, f) in scene.frames.iter().enumerate() {
            let cols = scene.frame_columns(t);
            assert_eq!(cols.len(), f.agents.len());
            for (r, a) in f.agents.iter().enumerate() {
                assert_eq!((cols.x[r], cols.y[r]), (a.centroid.x, a.centroid.y));
                assert_eq!(cols.half_sides[r], half_sides(a));
                assert_eq!(c.track_id(cols.track[r]), a.track_id);
                ids.push(a.track_id);
            }
        }
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(c.tracks(), ids.len());
        assert!(c.tracks() > 10, "a generated scene has traffic ({})", c.tracks());
        // Dense order is id order.
        assert!((1..c.tracks() as u32).all(|k| c.track_id(k - 1) < c.track_id(k)));
    }

    #[test]
    fn a_clone_rebuilds_its_columns_from_its_own_frames() {
        let scene = SceneSet::generated(Split::Heldout, Some(1)).load_all().unwrap().remove(0);
        let before = scene.frame_columns(3).x[0];
        let mut edited = scene.clone();
        edited.frames[3].agents[0].centroid.x += 10.0;
        assert_eq!(edited.frame_columns(3).x[0], before + 10.0);
        assert_eq!(scene.frame_columns(3).x[0], before);
    }

    #[test]
    #[should_panic(expected = "agent columns")]
    fn columns_of_frames_edited_after_use_are_refused() {
        let mut scene = SceneSet::generated(Split::Heldout, Some(1)).load_all().unwrap().remove(0);
        let _ = scene.frame_columns(3);
        scene.frames[3].agents.pop();
        let _ = scene.frame_columns(3);
    }
}
