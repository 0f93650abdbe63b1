//! Reads any supported dataset and writes it in D4RL layout:
//! `cargo run -p maple-data --example convert -- IN OUT.hdf5 [--gzip LEVEL]`.
fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        eprintln!("usage: convert IN OUT.hdf5 [--gzip LEVEL]");
        std::process::exit(2);
    }
    let gzip = args.iter().position(|a| a == "--gzip").and_then(|i| args.get(i + 1)?.parse().ok());
    let result = maple_data::read_dataset(&args[1], &maple_data::ReadOptions::default())
        .and_then(|ds| maple_data::write_d4rl(&args[2], &ds, &maple_data::WriteOptions { gzip }));
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
