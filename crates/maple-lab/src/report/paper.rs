//! The paper's own numbers, to print beside ours: Appendix F.6, Table 2 ("Comparisons of
//! different variants of MAPLE"), D4RL normalised score, mean ± std over seeds as printed
//! (the paper, App. F.6 Table 2; docs/REFERENCES.md R1.9). The appendix has no Hopper rows in this table; the
//! dataset "mixed" is D4RL's medium-replay.

use maple_train::config::DatasetKind;

/// `(task, kind, OSI-MAPLE, VariBAD-MAPLE, VariBAD, SAC, MOPO)`, the table's column order.
type Row = (
    &'static str,
    DatasetKind,
    &'static str,
    &'static str,
    &'static str,
    &'static str,
    &'static str,
);

const TABLE_2: [Row; 8] = [
    (
        "walker2d",
        DatasetKind::Random,
        "21.7 ± 0.3",
        "21.8 ± 0.2",
        "4.47 ± 1.9",
        "4.1",
        "13.6 ± 2.6",
    ),
    (
        "walker2d",
        DatasetKind::Medium,
        "56.3 ± 10.6",
        "81.1 ± 1.2",
        "4.5 ± 0.6",
        "0.9",
        "11.8 ± 19.3",
    ),
    (
        "walker2d",
        DatasetKind::MediumReplay,
        "76.7 ± 3.8",
        "54.2 ± 8.7",
        "10.8 ± 2.4",
        "3.5",
        "39.0 ± 9.6",
    ),
    (
        "walker2d",
        DatasetKind::MediumExpert,
        "73.8 ± 8.0",
        "70.0 ± 16.2",
        "-0.1 ± 0.0",
        "-0.1",
        "44.6 ± 12.9",
    ),
    (
        "halfcheetah",
        DatasetKind::Random,
        "38.4 ± 1.3",
        "41.2 ± 1.1",
        "37.8 ± 0.2",
        "30.5",
        "35.4 ± 1.5",
    ),
    (
        "halfcheetah",
        DatasetKind::Medium,
        "50.4 ± 1.9",
        "50.4 ± 3.4",
        "22.4 ± 3.7",
        "-4.3",
        "42.3 ± 1.6",
    ),
    (
        "halfcheetah",
        DatasetKind::MediumReplay,
        "59.0 ± 0.6",
        "56.7 ± 0.5",
        "42.2 ± 5.7",
        "-2.4",
        "53.1 ± 2.0",
    ),
    (
        "halfcheetah",
        DatasetKind::MediumExpert,
        "63.5 ± 6.5",
        "64.9 ± 6.4",
        "-0.2 ± 0.5",
        "1.8",
        "63.3 ± 38.0",
    ),
];

/// Table 2's score for our `algo` (`maple` = OSI-MAPLE, `varibad-maple`, `varibad`, `mopo`,
/// `sac-offline` = SAC) on `task` and a dataset whose file name gives its kind; `None` where
/// the table has no cell.
pub fn table_2(task: &str, dataset_label: &str, algo: &str) -> Option<&'static str> {
    let kind = DatasetKind::from_file_name(std::path::Path::new(dataset_label))?;
    let row = TABLE_2.iter().find(|r| r.0 == task && r.1 == kind)?;
    match algo {
        "maple" => Some(row.2),
        "varibad-maple" => Some(row.3),
        "varibad" => Some(row.4),
        "sac-offline" => Some(row.5),
        "mopo" => Some(row.6),
        _ => None,
    }
}

#[cfg(test)]
mod tests;
