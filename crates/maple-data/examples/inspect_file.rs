//! Prints the `maple inspect` report of a dataset: `cargo run -p maple-data --example
//! inspect_file -- PATH`.
fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: inspect_file PATH");
        std::process::exit(2);
    };
    match maple_data::inspect(&path) {
        Ok(report) => println!("{report}"),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
