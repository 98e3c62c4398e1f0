fn main() {
    let i: u64 = std::env::args().nth(1).unwrap().parse().unwrap();
    let s: f64 = std::env::args().nth(2).unwrap().parse().unwrap();
    println!("{}", scenarios::generated::diagnose_traffic(scenarios::generated::Split::Heldout, i, s));
}
