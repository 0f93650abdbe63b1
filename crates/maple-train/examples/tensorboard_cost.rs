//! What rewriting the TensorBoard events file after an epoch costs at the end of a long run:
//! a `metrics.csv` of 1,000 epochs × every column, turned into events and written atomically
//! (fsync included), as `run::epoch` does after every epoch.
//!   cargo run --release -p maple-train --example tensorboard_cost
use std::time::Instant;

use maple_train::run::METRIC_COLUMNS;
use maple_train::run::tensorboard::events_from_csv;

fn main() {
    let mut csv = METRIC_COLUMNS.join(",");
    csv.push('\n');
    for e in 0..1000usize {
        let row: Vec<String> = (0..METRIC_COLUMNS.len())
            .map(|c| {
                if c == 0 {
                    e.to_string()
                } else {
                    ((e * 31 + c) as f64 * 0.123_456_789).to_string()
                }
            })
            .collect();
        csv.push_str(&row.join(","));
        csv.push('\n');
    }
    let path = std::env::temp_dir().join("maple-tensorboard-cost/events.out.tfevents.maple");
    let reps = 20;
    let (mut build, mut write, mut bytes) = (0.0, 0.0, 0);
    for _ in 0..reps {
        let t = Instant::now();
        let b = events_from_csv(&csv);
        build += t.elapsed().as_secs_f64();
        let t = Instant::now();
        maple_core::atomic_write(&path, &b).unwrap();
        write += t.elapsed().as_secs_f64();
        bytes = b.len();
    }
    println!(
        "1000 epochs x {} columns: {bytes} bytes; build {:.2} ms, atomic write {:.2} ms (mean of {reps})",
        METRIC_COLUMNS.len(),
        1e3 * build / reps as f64,
        1e3 * write / reps as f64
    );
}
