use scenarios::generated::*;
use scenarios::stats::*;
use scenarios::AgentKind;
fn main() {
    let a: u64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(0);
    let n: u64 = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(10);
    let t = std::time::Instant::now();
    let mut st = vec![];
    for i in a..a+n {
        let (s, r) = generate_with_report(Split::Heldout, i).unwrap();
        let ss = scene_stats(&s);
        let mut vs = 0.0; let mut nv = 0; let mut np=0; let mut npk=0;
        for f in &s.frames { for ag in &f.agents { if ag.kind.is_vehicle() { if ag.speed_mps()>0.0 || true {vs += ag.speed_mps(); nv+=1;} if ag.speed_mps()==0.0 {npk+=1;} } else if ag.kind==AgentKind::Pedestrian {np+=1;} } }
        println!("{i} att={} want={} met={} ov={} apf={:.1} veh={:.1} ped={:.1} still={:.1} vmean={:.2} ego={:.2} red={} turn={} lc={} ped={} fol={} coll={}",
          r.attempts, r.wanted, r.wanted_met, r.agent_overlaps, ss.agents_total as f64/ss.frames as f64, nv as f64/248.0, np as f64/248.0, npk as f64/248.0, vs/nv as f64, ss.ego_speed_sum_mps/248.0, ss.events.red_light_stop, ss.events.turn, ss.events.lane_change, ss.events.pedestrian_crossing, ss.events.close_follower, ss.events.log_collisions);
        st.push(ss);
    }
    eprintln!("{:?}", t.elapsed());
    println!("{}", serde_json::to_string_pretty(&summarise("x".into(), &st)).unwrap());
}
