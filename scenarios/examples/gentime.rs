fn main() {
    let n: u64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(100);
    let t = std::time::Instant::now();
    let mut f = 0;
    for i in 0..n { f += scenarios::generated::generate(scenarios::generated::Split::Heldout, i).unwrap().frames.len(); }
    println!("{n} scenes {f} frames in {:?}", t.elapsed());
}
