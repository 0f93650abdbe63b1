use super::*;
use crate::fixtures::{axis, cell, table3_axes};

#[test]
fn a_cell_is_mean_and_standard_error_over_its_seeds() {
    let c = cell("w", &[0, 0, 0], &[10.0, 20.0]);
    // Sample std 7.07, over √2: 5.
    assert!((c.standard_error().unwrap() - 5.0).abs() < 1e-12);
    assert_eq!(c.mean_se(), "15.0 ± 5.0");
    assert_eq!(cell("w", &[0, 0, 0], &[3.0]).mean_se(), "3.0 ± –");
    assert_eq!(c.label(&table3_axes(), &[0, 1, 2]), "m=7 H=5 λ=1.0");
}

#[test]
fn table3_is_a_row_per_task_and_setting_the_best_of_each_task_in_bold() {
    let scored = [
        ("walker", [0, 0, 0], 10.0),
        ("walker", [0, 0, 0], 20.0),
        ("hopper", [0, 0, 0], 3.0),
        ("walker", [0, 2, 2], 50.0),
    ]
    .map(|(t, s, score)| Scored { task: t.into(), setting: s.to_vec(), score });
    let t = table3(&cells(&scored), &table3_axes());
    let rows: Vec<&str> = t.lines().filter(|l| l.starts_with('|')).collect();
    assert_eq!(
        rows,
        [
            "| task | m | H | λ | score | n |",
            "|---|---:|---:|---:|---:|---:|",
            "| hopper | 7 | 5 | 1.0 | **3.0 ± –** | 1 |",
            "| walker | 7 | 5 | 1.0 | 15.0 ± 5.0 | 2 |",
            "| walker | 7 | 40 | 0.05 | **50.0 ± –** | 1 |",
        ]
    );
}

#[test]
fn best_and_loosest_per_first_axis() {
    let cells = vec![
        cell("w", &[0, 0, 0], &[30.0]),
        cell("w", &[0, 1, 1], &[20.0]),
        cell("w", &[0, 2, 2], &[10.0]),
        cell("w", &[1, 0, 0], &[40.0]),
        cell("w", &[1, 2, 2], &[60.0]),
    ];
    let t = best_vs_loosest(&cells, &table3_axes());
    assert!(
        t.contains("| w | 7 | m=7 H=5 λ=1.0 | 30.0 ± – | 5 | 1.0 | m=7 H=40 λ=0.05 | 10.0 ± – |"),
        "{t}"
    );
    assert!(
        t.contains(
            "| w | 20 | m=20 H=40 λ=0.05 | 60.0 ± – | 40 | 0.05 | m=20 H=40 λ=0.05 | 60.0 ± – |"
        ),
        "{t}"
    );
}

/// F.3's grid varies m and H at a fixed λ per task: the loosest column (H = 40) is there.
#[test]
fn the_loosest_column_is_shown_when_only_h_varies() {
    let axes = vec![axis("models", &["7", "50"]), axis("set.horizon", &["10", "40"])];
    let cells = vec![
        cell("w", &[0, 0], &[30.0]),
        cell("w", &[0, 1], &[10.0]),
        cell("w", &[1, 0], &[20.0]),
        cell("w", &[1, 1], &[25.0]),
    ];
    let t = best_vs_loosest(&cells, &axes);
    assert!(t.contains("loosest (max H, then min λ)"), "{t}");
    assert!(t.contains("| w | 7 | m=7 H=10 | 30.0 ± – | 10 | – | m=7 H=40 | 10.0 ± – |"), "{t}");
    assert!(t.contains("| w | 50 | m=50 H=40 | 25.0 ± – | 40 | – | m=50 H=40 | 25.0 ± – |"), "{t}");
}
