//! `bench score`: the metrics of a given ego trajectory on one scene. The trajectory file is
//! JSON `{"x": [...], "y": [...], "yaw": [...]}`: world poses of the scene's frame, in metres and
//! radians, one per frame from frame 0.

use std::path::{Path, PathBuf};

use scenarios::{Point, Scene};
use serde::{Deserialize, Serialize};

use crate::agents::AgentMode;
use crate::kinematics::EgoPose;
use crate::metrics::{score_in, SceneMetrics};

/// A pose farther than this from the logged ego (farther than any drive of a scene goes) is in
/// another frame or in other units, and its metrics would overflow into nonsense, m.
pub const FARTHEST_M: f64 = 100_000.0;

/// A trajectory file that cannot be scored on its scene.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a trajectory of the scene.
    #[error("{path}: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, and at which pose.
        what: String,
    },
}

/// The file's layout.
#[derive(Deserialize)]
struct TrajectoryFile {
    x: Vec<f64>,
    y: Vec<f64>,
    yaw: Vec<f64>,
}

/// Reads the trajectory in `path` as poses of `scene`: one per frame, finite, in its world frame.
pub fn read_trajectory(path: &Path, scene: &Scene) -> Result<Vec<EgoPose>, TrajectoryError> {
    let invalid = |what: String| TrajectoryError::Invalid { path: path.to_path_buf(), what };
    let text = std::fs::read_to_string(path).map_err(|source| TrajectoryError::Io { path: path.into(), source })?;
    let t: TrajectoryFile = serde_json::from_str(&text)
        .map_err(|e| invalid(format!("expected {{\"x\": [...], \"y\": [...], \"yaw\": [...]}}: {e}")))?;
    let n = scene.frames.len();
    if t.x.len() != n || t.y.len() != n || t.yaw.len() != n {
        return Err(invalid(format!(
            "scene {} has {n} frames, the trajectory has x {}, y {}, yaw {} values",
            scene.id,
            t.x.len(),
            t.y.len(),
            t.yaw.len()
        )));
    }
    if let Some(i) = (0..n).find(|&i| !(t.x[i].is_finite() && t.y[i].is_finite() && t.yaw[i].is_finite())) {
        return Err(invalid(format!("pose {i} is not finite")));
    }
    for (i, f) in scene.frames.iter().enumerate() {
        let d = Point::new(t.x[i], t.y[i]).distance(f.ego.position);
        if d.is_nan() || d > FARTHEST_M {
            return Err(invalid(format!(
                "pose {i} is {d:.3e} m from the logged ego of scene {} (at most {FARTHEST_M} m): poses must be in the \
                 scene's world frame, in metres",
                scene.id
            )));
        }
    }
    Ok((0..n).map(|i| EgoPose { position: Point::new(t.x[i], t.y[i]), yaw_rad: t.yaw[i], speed_mps: 0.0 }).collect())
}

/// One frame of a scored trajectory, as `bench score` prints it.
#[derive(Clone, Debug, Serialize)]
pub struct ScoredFrame {
    /// `front`, `rear`, `side` or `none`.
    pub collision: &'static str,
    /// The track hit, if any.
    pub collision_track_id: Option<u64>,
    /// nuPlan's class of the collision, if any.
    pub collision_class: Option<&'static str>,
    /// Whether the ego was at fault for it.
    pub at_fault: bool,
    /// Time to collision, s, where one is projected.
    pub ttc_s: Option<f64>,
    /// Distance to the logged ego, m.
    pub displacement_m: f64,
    /// Distance to the logged ego path, m.
    pub d2r_m: Option<f64>,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Acceleration, m/s².
    pub accel_mps2: f64,
}

/// What `bench score` prints: each frame, and the scene's metrics with its failure count.
#[derive(Clone, Debug, Serialize)]
pub struct ScoreReport {
    /// Per frame, from frame 0.
    pub frames: Vec<ScoredFrame>,
    /// The scene's metrics.
    pub summary: ScoreSummary,
}

/// The scene's metrics of a scored trajectory.
#[derive(Clone, Debug, Serialize)]
pub struct ScoreSummary {
    /// Every metric of the scene.
    #[serde(flatten)]
    pub metrics: SceneMetrics,
    /// [`SceneMetrics::failure`].
    pub failure: usize,
    /// The scene scored.
    pub scene_id: String,
}

/// Scores `poses` on `scene` against its agents as `mode` has them.
pub fn score_trajectory(scene: &Scene, mode: AgentMode, poses: &[EgoPose]) -> ScoreReport {
    let (frames, m) = score_in(scene, mode, poses);
    let frames = frames
        .iter()
        .map(|f| ScoredFrame {
            collision: f.collision.map(|c| c.name()).unwrap_or("none"),
            collision_track_id: f.collision_track_id,
            collision_class: f.collision_class.map(|c| c.name()),
            at_fault: f.at_fault,
            ttc_s: f.ttc_s,
            displacement_m: f.displacement_m,
            d2r_m: f.d2r_m,
            speed_mps: f.speed_mps,
            accel_mps2: f.accel_mps2,
        })
        .collect();
    ScoreReport { frames, summary: ScoreSummary { failure: m.failure(), metrics: m, scene_id: scene.id.clone() } }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_logged_trajectory_reads_back_and_a_bad_one_names_its_pose() {
        let scene = scenarios::generated::generate(scenarios::generated::Split::Heldout, 0).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.json");
        let mut xs: Vec<f64> = scene.frames.iter().map(|f| f.ego.position.x).collect();
        let ys: Vec<f64> = scene.frames.iter().map(|f| f.ego.position.y).collect();
        let yaws: Vec<f64> = scene.frames.iter().map(|f| f.ego.yaw_rad).collect();
        let write = |xs: &[f64]| std::fs::write(&path, serde_json::json!({"x": xs, "y": ys, "yaw": yaws}).to_string());
        write(&xs).unwrap();
        let poses = read_trajectory(&path, &scene).unwrap();
        let report = score_trajectory(&scene, AgentMode::Log, &poses);
        assert_eq!(report.summary.failure, 0);
        assert_eq!(report.frames.len(), scene.frames.len());
        xs[7] = 1e9;
        write(&xs).unwrap();
        let err = read_trajectory(&path, &scene).unwrap_err().to_string();
        assert!(err.contains("t.json") && err.contains("pose 7"), "{err}");
        write(&xs[1..]).unwrap();
        assert!(read_trajectory(&path, &scene).unwrap_err().to_string().contains("frames"));
    }
}
