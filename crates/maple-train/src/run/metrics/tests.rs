use super::*;

#[test]
fn metric_columns_are_unique_and_rows_fit_them() {
    let mut c = METRIC_COLUMNS.to_vec();
    c.sort();
    c.dedup();
    assert_eq!(c.len(), METRIC_COLUMNS.len());
    let m = EpochMetrics {
        epoch: 0,
        updates: 1,
        epoch_secs: 0.0,
        rollout_secs: 0.0,
        update_secs: 0.0,
        eval_secs: 0.0,
        rollout: RolloutStats::default(),
        model_pool_rows: 0,
        train: UpdateMeans::default(),
        eval_return_mean: f64::NAN,
        eval_return_std: f64::NAN,
        eval_length_mean: f64::NAN,
        eval_normalized_score: f64::NAN,
        refreshed: true,
    };
    assert_eq!(m.csv_row().split(',').count(), METRIC_COLUMNS.len());
}

/// A `metrics.csv` from before the `train/vae_*` columns (the 32 of then) resumes into
/// today's columns: its values kept by name, the new columns NaN; today's file unchanged.
#[test]
fn an_older_metrics_csv_is_brought_to_the_current_columns() {
    let old: Vec<&str> =
        METRIC_COLUMNS.iter().copied().filter(|c| !c.starts_with("train/vae_")).collect();
    assert_eq!(old.len(), 32);
    let row = |cols: &[&str]| -> String {
        cols.iter().enumerate().map(|(i, _)| i.to_string()).collect::<Vec<_>>().join(",")
    };
    let csv = format!("{}\n{}\n{}\n", old.join(","), row(&old), row(&old));
    let new = with_current_columns(&csv);
    let lines: Vec<&str> = new.lines().collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0], METRIC_COLUMNS.join(","));
    for l in &lines[1..] {
        let cells: Vec<&str> = l.split(',').collect();
        assert_eq!(cells.len(), METRIC_COLUMNS.len());
        for (c, v) in METRIC_COLUMNS.iter().zip(&cells) {
            match old.iter().position(|o| o == c) {
                Some(k) => assert_eq!(*v, k.to_string(), "{c}"),
                None => assert_eq!(*v, "NaN", "{c}"),
            }
        }
    }
    assert_eq!(with_current_columns(&new), new);
}
