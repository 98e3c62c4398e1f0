//! Metrics on the real Lyft sample scene (`../shared/data/l5kit-sample`; skipped with a message
//! where it is absent), for fixed trajectories, checked against an independent computation.

use std::path::PathBuf;

use harness::collision::CollisionType;
use harness::kinematics::EgoPose;
use harness::metrics::{logged_poses, score};
use scenarios::geometry::Point;
use scenarios::{AgentState, Scene};

fn sample() -> Option<Scene> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/l5kit-sample/single_scene.zarr");
    if !p.exists() {
        eprintln!("skipping: {} is absent (the shared test data is not part of a clone)", p.display());
        return None;
    }
    let mut out = None;
    scenarios::lyft::read_scenes(&p, |s| {
        out = Some(s);
        Ok(())
    })
    .unwrap();
    out
}

/// Corners of a box, counter-clockwise from front-left.
fn corners(c: Point, yaw: f64, l: f64, w: f64) -> [Point; 4] {
    let f = Point::from_heading(yaw) * (0.5 * l);
    let s = Point::from_heading(yaw).perp_left() * (0.5 * w);
    [c + f + s, c - f + s, c - f - s, c + f - s]
}

fn inside(p: Point, a: &AgentState) -> bool {
    let d = p - a.centroid;
    let (s, c) = a.yaw_rad.sin_cos();
    let (x, y) = (c * d.x + s * d.y, -s * d.x + c * d.y);
    x.abs() <= 0.5 * a.extent.length_m + 1e-9 && y.abs() <= 0.5 * a.extent.width_m + 1e-9
}

/// Separating-axis overlap test of two rectangles given by their corners.
fn overlap(a: &[Point; 4], b: &[Point; 4]) -> bool {
    for poly in [a, b] {
        for i in 0..4 {
            let edge = poly[(i + 1) % 4] - poly[i];
            let axis = edge.perp_left();
            let proj = |q: &[Point; 4]| {
                q.iter()
                    .map(|p| p.dot(axis))
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
            };
            let ((a0, a1), (b0, b1)) = (proj(a), proj(b));
            if a1 < b0 - 1e-9 || b1 < a0 - 1e-9 {
                return false;
            }
        }
    }
    true
}

/// l5kit's typing, computed independently: overlap by separating axes, side lengths by sampling
/// each ego side at 4,000 points.
fn expected_collision(scene: &Scene, t: usize, pose: &EgoPose) -> Option<(CollisionType, u64)> {
    let e = scene.ego_extent;
    let ego = corners(pose.position, pose.yaw_rad, e.length_m, e.width_m);
    let [fl, rl, rr, fr] = ego;
    let sides = [(fl, fr), (rr, rl), (fl, rl), (fr, rr)];
    for a in &scene.frames[t].agents {
        let ab = corners(a.centroid, a.yaw_rad, a.extent.length_m, a.extent.width_m);
        if !overlap(&ego, &ab) {
            continue;
        }
        let n = 4000;
        let lens: Vec<usize> = sides
            .iter()
            .map(|(p, q)| (0..=n).filter(|k| inside(*p + (*q - *p) * (*k as f64 / n as f64), a)).count())
            .collect();
        let side_len = [e.width_m, e.width_m, e.length_m, e.length_m];
        let mut best = 0;
        for k in 1..4 {
            if lens[k] as f64 * side_len[k] > lens[best] as f64 * side_len[best] {
                best = k;
            }
        }
        let kind = match best {
            0 => CollisionType::Front,
            1 => CollisionType::Rear,
            _ => CollisionType::Side,
        };
        return Some((kind, a.track_id));
    }
    None
}

fn check(scene: &Scene, poses: &[EgoPose], what: &str) -> usize {
    let (frames, _) = score(scene, poses);
    let logged: Vec<Point> = scene.frames.iter().map(|f| f.ego.position).collect();
    let scored = scene.frames.len() * 4 / 5;
    let mut hits = 0;
    for (t, f) in frames.iter().enumerate() {
        let want = expected_collision(scene, t, &poses[t]);
        assert_eq!(f.collision.zip(f.collision_track_id), want, "{what}: frame {t}");
        hits += want.is_some() as usize;
        let d2r = logged.iter().map(|r| r.distance(poses[t].position)).fold(f64::INFINITY, f64::min);
        match f.d2r_m {
            Some(d) => assert!(t < scored && (d - d2r).abs() < 1e-9, "{what}: frame {t} d2r {d} vs {d2r}"),
            None => assert!(t >= scored, "{what}: frame {t} must be scored"),
        }
    }
    hits
}

#[test]
fn fixed_trajectories_on_the_lyft_sample() {
    let Some(scene) = sample() else { return };
    let log = logged_poses(&scene);
    assert_eq!(check(&scene, &log, "log"), 0, "the logged ego touches nobody");
    let (_, m) = score(&scene, &log);
    assert_eq!((m.ade_m, m.d2r_max_m, m.failure()), (0.0, 0.0, 0));

    let left: Vec<EgoPose> = log
        .iter()
        .map(|p| EgoPose { position: p.position + Point::from_heading(p.yaw_rad).perp_left() * 1.0, ..*p })
        .collect();
    check(&scene, &left, "log shifted 1 m left");
    let (frames, m) = score(&scene, &left);
    assert!((m.ade_m - 1.0).abs() < 1e-9);
    assert!(frames.iter().filter_map(|f| f.d2r_m).all(|d| d <= 1.0 + 1e-9));
    assert!(!m.d2r_fail);

    let frozen = vec![log[0]; log.len()];
    let hits = check(&scene, &frozen, "ego frozen at its first pose");
    let (_, m) = score(&scene, &frozen);
    assert!(m.passive, "a frozen ego is far slower than the log");
    assert!(hits > 0, "traffic behind the frozen ego runs into it");
    assert!(m.cr_frames > 0, "a frozen ego is rear-ended");
}
