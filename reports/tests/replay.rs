//! `bench replay`: the worst units of a real run as a Rerun recording per unit in one `.rrd`
//! (decoded back here) and as MCAP (read back with the mcap crate).

use std::collections::{BTreeMap, BTreeSet};

use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

mod common;

#[test]
fn worst_units_replay_as_rerun_and_mcap() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    common::run_baselines(dir, 4, &[0, 1]);
    let k = 3;
    let mcap_path = dir.join("worst.mcap");
    let (units, wrote) = reports::replay(dir, k, Some(&mcap_path)).unwrap();
    assert_eq!(units.len(), k);
    assert_eq!(wrote.first(), Some(&dir.join("worst.rrd")));
    assert_eq!(wrote.last(), Some(&mcap_path));
    for u in &units {
        let still = dir.join("worst").join(format!("{}.svg", u.name()));
        assert!(wrote.contains(&still));
        assert!(std::fs::read_to_string(&still).unwrap().contains("sim-ego"));
    }
    // Worst first: failure events never increase down the ranking, and log replay (no failure)
    // is not among the worst.
    assert!(units.windows(2).all(|w| w[0].failure_events >= w[1].failure_events));
    assert!(units[0].failure_events > 0);
    assert!(units.iter().all(|u| u.planner != "log-replay"));

    // The .rrd decodes: one recording per unit, each with the map, agents, both egos and plots.
    let file = std::io::BufReader::new(std::fs::File::open(dir.join("worst.rrd")).unwrap());
    let mut entities: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for msg in DecoderApp::decode_lazy(file) {
        match msg.unwrap() {
            LogMsg::ArrowMsg(store, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                entities.entry(store.recording_id().to_string()).or_default().insert(chunk.entity_path().to_string());
            }
            LogMsg::SetStoreInfo(_) | LogMsg::BlueprintActivationCommand(_) => {}
        }
    }
    let want: BTreeSet<String> = units.iter().map(|u| u.name()).collect();
    assert_eq!(entities.keys().cloned().collect::<BTreeSet<_>>(), want);
    for (rec, paths) in &entities {
        for e in [
            "/map/lanes",
            "/map/crosswalks",
            "/agents",
            "/log/ego_path",
            "/sim/ego",
            "/plots/speed_mps",
            "/plots/d2r_m",
        ] {
            assert!(paths.contains(e), "{rec} lacks {e}: {paths:?}");
        }
    }
    let collided = units.iter().find(|u| u.collision_frames > 0).expect("a worst unit collides");
    assert!(entities[&collided.name()].contains("/events/collision"));

    // The MCAP reads back: three topics per unit, a SceneUpdate per frame plus the map.
    let bytes = std::fs::read(&mcap_path).unwrap();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert!(serde_json::from_slice::<serde_json::Value>(&m.data).is_ok());
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
    }
    for u in &units {
        let scene = per_topic.get(&format!("/worst/{}/scene", u.name())).copied().unwrap_or(0);
        assert_eq!(scene, 249, "{}: the map and 248 frames", u.name());
        assert_eq!(per_topic[&format!("/worst/{}/ego", u.name())], 248);
    }
}
