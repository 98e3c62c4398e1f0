//! # reports — what a researcher takes away from bench
//!
//! For now: a top-view picture of a scene as SVG ([`scene_svg`]): lanes, crosswalks, stop lines,
//! the agents of one frame coloured by kind, and the logged ego path. Tables, plots and Rerun
//! playback of the worst scenes land here as the simulator's results exist.
mod scene_svg;

pub use scene_svg::{scene_svg, SvgOptions};
