use super::*;

#[test]
fn metric_columns_are_unique_and_rows_fit_them() {
    let mut c = METRIC_COLUMNS.to_vec();
    c.sort();
    c.dedup();
    assert_eq!(c.len(), METRIC_COLUMNS.len());
    let m = epoch_row(UpdateMeans::default(), f64::NAN);
    assert_eq!(m.csv_row().split(',').count(), METRIC_COLUMNS.len());
}

/// Epoch 0's record with these update means and every evaluation field `eval`.
fn epoch_row(train: UpdateMeans, eval: f64) -> EpochMetrics {
    EpochMetrics {
        epoch: 0,
        updates: 1,
        epoch_secs: 0.0,
        rollout_secs: 0.0,
        update_secs: 0.0,
        eval_secs: 0.0,
        rollout: RolloutStats::default(),
        model_pool_rows: 0,
        train,
        eval_return_mean: eval,
        eval_return_std: eval,
        eval_length_mean: eval,
        eval_normalized_score: eval,
        refreshed: true,
    }
}

/// Whether `c` is one of the comparison suite's term columns.
fn suite(c: &str) -> bool {
    SuiteTerms::default().columns().iter().any(|(t, _)| *t == c)
}

/// A `metrics.csv` from before the `train/vae_*` and the suite's columns (the 32 of then) resumes into
/// today's columns: its values kept by name, the new columns NaN; today's file unchanged.
#[test]
fn an_older_metrics_csv_is_brought_to_the_current_columns() {
    let old: Vec<&str> = METRIC_COLUMNS
        .iter()
        .copied()
        .filter(|c| !c.starts_with("train/vae_") && !suite(c))
        .collect();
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

/// The suite's terms are means over the updates that computed them: TD3+BC's λ over its actor
/// steps only, a term no update computed absent from `named` and NaN in the row, in the
/// header's order right after the VAE columns.
#[test]
fn suite_terms_average_over_the_updates_that_computed_them() {
    let actor = |l: f64| UpdateMeans {
        actor_loss: 1.0,
        terms: SuiteTerms { bc_lambda: PartialMean::of(l), ..SuiteTerms::default() },
        ..UpdateMeans::default()
    };
    let mut sum = UpdateMeans::default();
    for u in [actor(2.0), UpdateMeans::default(), actor(4.0), UpdateMeans::default()] {
        sum.add(&u);
    }
    sum.scale(4);
    assert_eq!(sum.actor_loss, 0.5);
    assert_eq!(sum.terms.bc_lambda.value(), Some(3.0));
    assert_eq!(sum.terms.cql_gap.value(), None);
    let named: Vec<&str> = sum.named().iter().map(|(c, _)| *c).collect();
    assert!(named.contains(&"train/bc_lambda") && !named.contains(&"train/cql_gap"));
    let at = METRIC_COLUMNS.iter().position(|c| *c == "train/vae_kl").unwrap() + 1;
    let terms: Vec<&str> = sum.terms.columns().iter().map(|(c, _)| *c).collect();
    assert_eq!(&METRIC_COLUMNS[at..at + terms.len()], &terms[..]);
    let m = epoch_row(sum, 1.0);
    let row = m.csv_row();
    let cells: Vec<&str> = row.split(',').collect();
    let cell = |c: &str| cells[METRIC_COLUMNS.iter().position(|x| *x == c).unwrap()];
    assert_eq!((cell("train/bc_lambda"), cell("train/cql_gap")), ("3", "NaN"));
    assert_eq!(cell("eval/return_mean"), "1");
}
