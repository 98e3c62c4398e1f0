use learned::*;
fn main() {
    let mut profile = Profile::named(&std::env::args().nth(1).unwrap()).unwrap();
    let method = Method::from_name(&std::env::args().nth(2).unwrap()).unwrap();
    let steps: usize = std::env::args().nth(3).unwrap().parse().unwrap();
    let lr: f64 = std::env::args().nth(4).unwrap().parse().unwrap();
    profile.bptt.steps = steps;
    profile.bc.steps = steps;
    profile.bptt.lr = lr;
    profile.bptt.lr_end = lr;
    profile.bc.lr = lr;
    profile.bc.lr_end = lr;
    profile.eval_every = (steps / 10).max(1);
    if let Ok(d) = std::env::var("D") {
        profile.backbone.d_model = d.parse().unwrap();
    }
    if let Ok(d) = std::env::var("L") {
        profile.backbone.subgraph_layers = d.parse().unwrap();
    }
    if let Ok(d) = std::env::var("H") {
        profile.backbone.head_hidden = d.parse().unwrap();
    }
    if let Some(n) = std::env::args().nth(5) {
        profile.train_scenes = n.parse().unwrap();
    }
    let data = checkpoint::training_data(&profile, Some(std::path::Path::new("/root/.cache/bench"))).unwrap();
    let t0 = std::time::Instant::now();
    let t = train::train(method, &profile, 0, &data.train, &data.val, tch::Device::Cpu, None, |e| {
        if let train::TrainEvent::Curve(p) = e {
            println!("{:?} {:.1}s", p, t0.elapsed().as_secs_f64())
        }
    })
    .unwrap();
    println!("samples/s {:.1}", t.samples_per_s);
}
