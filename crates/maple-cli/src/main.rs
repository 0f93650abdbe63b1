//! The `maple` command-line tool.
fn main() {
    println!("maple: under construction");
}
