//! A top view of a scene as SVG: map, agents of one frame coloured by kind, the logged ego path,
//! and, for a replayed unit, the simulated ego with its trail.

use std::fmt::Write;

use scenarios::{AgentKind, AgentState, LightState, Point, Scene};

/// What to draw.
#[derive(Clone, Debug)]
pub struct SvgOptions {
    /// Frame whose agents and lights are drawn.
    pub frame: usize,
    /// Half-size of the square view around the ego at that frame, m.
    pub half_view_m: f64,
    /// Picture width and height, px.
    pub size_px: u32,
    /// Simulated ego poses (position, heading) from frame 0, for a replayed unit: its trail up to
    /// `frame` and its box there are drawn in orange, and the view centres on it.
    pub sim_ego: Vec<(Point, f64)>,
    /// The agents of `frame` as a closed loop with reactive agents simulated them, drawn in
    /// place of the logged ones (which are then outlined faintly); `None` draws the log's.
    pub sim_agents: Option<Vec<AgentState>>,
}

impl Default for SvgOptions {
    fn default() -> Self {
        SvgOptions { frame: 0, half_view_m: 80.0, size_px: 900, sim_ego: Vec::new(), sim_agents: None }
    }
}

fn kind_colour(kind: AgentKind) -> &'static str {
    match kind {
        AgentKind::Car => "#4c78a8",
        AgentKind::Bus => "#f58518",
        AgentKind::Truck => "#b279a2",
        AgentKind::Cyclist => "#54a24b",
        AgentKind::Pedestrian => "#e45756",
        AgentKind::Other => "#9d755d",
    }
}

/// Renders frame `opts.frame` of `scene` as an SVG document (x east, y north).
pub fn scene_svg(scene: &Scene, opts: &SvgOptions) -> String {
    let frame = &scene.frames[opts.frame.min(scene.frames.len() - 1)];
    let sim_at = opts.sim_ego.get(opts.frame.min(opts.sim_ego.len().saturating_sub(1))).copied();
    let c = sim_at.map(|(p, _)| p).unwrap_or(frame.ego.position);
    let h = opts.half_view_m;
    let k = opts.size_px as f64 / (2.0 * h);
    let tx = |p: Point| ((p.x - c.x + h) * k, (h - (p.y - c.y)) * k);
    let poly = |pts: &[Point]| {
        pts.iter()
            .map(|p| {
                let (x, y) = tx(*p);
                format!("{x:.1},{y:.1}")
            })
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{0}" height="{0}" viewBox="0 0 {0} {0}"><rect width="100%" height="100%" fill="#f4f4f0"/>"##,
        opts.size_px
    );
    let near = |pts: &[Point]| pts.iter().any(|p| (p.x - c.x).abs() < h * 1.5 && (p.y - c.y).abs() < h * 1.5);
    for lane in scene.map.lanes() {
        if !near(&lane.centerline) {
            continue;
        }
        let mut outline = lane.left_boundary.clone();
        outline.extend(lane.right_boundary.iter().rev());
        let fill = if lane.in_junction { "#d9d9d4" } else { "#cfcfca" };
        let _ = writeln!(s, r#"<polygon points="{}" fill="{fill}" stroke="none"/>"#, poly(&outline));
    }
    for lane in scene.map.lanes() {
        if !near(&lane.centerline) || lane.in_junction {
            continue;
        }
        for b in [&lane.left_boundary, &lane.right_boundary] {
            let _ = writeln!(s, r##"<polyline points="{}" fill="none" stroke="#ffffff" stroke-width="1"/>"##, poly(b));
        }
    }
    for lane in scene.map.lanes() {
        if !near(&lane.centerline) {
            continue;
        }
        let colour = match frame.light_of(lane.id) {
            Some(LightState::Red) => "#d62728",
            Some(LightState::Yellow) => "#e6b800",
            Some(LightState::Green) => "#2ca02c",
            _ => "#9a9a94",
        };
        let width = if frame.light_of(lane.id).is_some() { 1.6 } else { 0.6 };
        let _ = writeln!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="{width}" stroke-dasharray="4 3"/>"#,
            poly(&lane.centerline)
        );
    }
    for cw in scene.map.crosswalks() {
        if near(&cw.polygon) {
            let _ = writeln!(
                s,
                r##"<polygon points="{}" fill="#ffffff" fill-opacity="0.7" stroke="#777" stroke-width="0.5"/>"##,
                poly(&cw.polygon)
            );
        }
    }
    for sl in scene.map.stop_lines() {
        if near(&sl.line) {
            let _ =
                writeln!(s, r##"<polyline points="{}" stroke="#222" stroke-width="2" fill="none"/>"##, poly(&sl.line));
        }
    }
    let path = scene.ego_path();
    let _ = writeln!(
        s,
        r##"<polyline points="{}" fill="none" stroke="#111" stroke-width="2" stroke-opacity="0.6"/>"##,
        poly(&path)
    );
    if opts.sim_agents.is_some() {
        for a in &frame.agents {
            let _ = writeln!(
                s,
                r##"<polygon class="logged-agent" points="{}" fill="none" stroke="#888" stroke-width="0.5" stroke-dasharray="2,2"/>"##,
                poly(&a.footprint().corners())
            );
        }
    }
    for a in opts.sim_agents.as_ref().unwrap_or(&frame.agents) {
        let _ = writeln!(
            s,
            r##"<polygon class="agent" points="{}" fill="{}" stroke="#222" stroke-width="0.5"/>"##,
            poly(&a.footprint().corners()),
            kind_colour(a.kind)
        );
    }
    if let Some((p, yaw)) = sim_at {
        let trail: Vec<Point> = opts.sim_ego.iter().take(opts.frame + 1).map(|(p, _)| *p).collect();
        let _ =
            writeln!(s, r##"<polyline points="{}" fill="none" stroke="#ff7043" stroke-width="2.5"/>"##, poly(&trail));
        let sim = scene.ego_extent.at(p, yaw);
        let _ = writeln!(
            s,
            r##"<polygon class="sim-ego" points="{}" fill="#ff7043" stroke="#000" stroke-width="1.2"/>"##,
            poly(&sim.corners())
        );
    }
    let ego = scene.ego_extent.at(frame.ego.position, frame.ego.yaw_rad);
    let _ = writeln!(
        s,
        r##"<polygon points="{}" fill="#ffd400" stroke="#000" stroke-width="1.2"/>"##,
        poly(&ego.corners())
    );
    let _ = writeln!(
        s,
        r##"<text x="10" y="22" font-family="sans-serif" font-size="16" fill="#222">{} · frame {} · t = {:.1} s · {} agents · ego {:.1} m/s</text>"##,
        scene.id,
        opts.frame,
        frame.timestamp_s,
        frame.agents.len(),
        frame.ego.speed_mps
    );
    let mut legend = vec![
        ("logged ego", "#ffd400"),
        ("car", "#4c78a8"),
        ("bus", "#f58518"),
        ("truck", "#b279a2"),
        ("cyclist", "#54a24b"),
        ("pedestrian", "#e45756"),
    ];
    if sim_at.is_some() {
        legend.insert(0, ("simulated ego", "#ff7043"));
    }
    for (i, (name, col)) in legend.iter().enumerate() {
        let y = 44 + 20 * i;
        let _ = writeln!(
            s,
            r##"<rect x="10" y="{}" width="14" height="14" fill="{col}" stroke="#222"/><text x="30" y="{}" font-family="sans-serif" font-size="14">{name}</text>"##,
            y - 12,
            y
        );
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svg_draws_every_agent_of_the_frame() {
        let scene = scenarios::generated::generate(scenarios::generated::Split::Heldout, 0).unwrap();
        let svg = scene_svg(&scene, &SvgOptions { frame: 10, ..Default::default() });
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        let agents = scene.frames[10].agents.len();
        assert!(agents > 0);
        assert_eq!(svg.matches(r#"class="agent""#).count(), agents);
        assert!(!svg.contains("sim-ego"));
        let sim: Vec<(Point, f64)> =
            scene.frames.iter().map(|f| (f.ego.position + Point::new(3.0, 0.0), 0.0)).collect();
        let svg = scene_svg(&scene, &SvgOptions { frame: 10, sim_ego: sim, ..Default::default() });
        assert_eq!(svg.matches(r#"class="sim-ego""#).count(), 1);
        // Simulated agents are drawn where the run had them, the logged ones outlined beside them.
        let mut moved = scene.frames[10].agents.clone();
        moved[0].centroid = moved[0].centroid + Point::new(-7.0, 0.0);
        let opts = SvgOptions { frame: 10, sim_agents: Some(moved.clone()), ..Default::default() };
        let svg = scene_svg(&scene, &opts);
        assert_eq!(svg.matches(r#"class="agent""#).count(), agents);
        assert_eq!(svg.matches(r#"class="logged-agent""#).count(), agents);
        let agent_lines =
            |svg: &str| svg.lines().filter(|l| l.contains(r#"class="agent""#)).map(str::to_string).collect::<Vec<_>>();
        let logged = agent_lines(&scene_svg(&scene, &SvgOptions { frame: 10, ..Default::default() }));
        let simulated = agent_lines(&svg);
        let differing = logged.iter().zip(&simulated).filter(|(a, b)| a != b).count();
        assert_eq!(differing, 1, "only the moved agent is drawn elsewhere");
    }
}
