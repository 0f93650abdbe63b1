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

/// `(task, kind, TD3+BC, IQL, CQL, COMBO, MOBILE)`: the D4RL-v2 normalised scores each
/// method's paper published (TD3+BC, CQL, COMBO, MOBILE as compiled in Lin et al. 2024, arXiv
/// 2405.17031, Table 1; IQL from its own Table 1), mean over seeds; `""` = not reported. Source
/// list and reproductions: docs/ALGORITHM.md, "Comparison suite".
type SuiteRow = (&'static str, DatasetKind, [&'static str; 5]);

const SUITE_V2: [SuiteRow; 12] = [
    ("halfcheetah", DatasetKind::Random, ["11.0", "", "31.3", "38.8", "39.3"]),
    ("hopper", DatasetKind::Random, ["8.5", "", "5.3", "17.9", "31.9"]),
    ("walker2d", DatasetKind::Random, ["1.6", "", "5.4", "7.0", "17.9"]),
    ("halfcheetah", DatasetKind::Medium, ["48.3", "47.4", "46.9", "54.2", "74.6"]),
    ("hopper", DatasetKind::Medium, ["59.3", "66.2", "61.9", "97.2", "106.6"]),
    ("walker2d", DatasetKind::Medium, ["83.7", "78.3", "79.5", "81.9", "87.7"]),
    ("halfcheetah", DatasetKind::MediumReplay, ["44.6", "44.2", "45.3", "55.1", "71.7"]),
    ("hopper", DatasetKind::MediumReplay, ["60.9", "94.7", "86.3", "89.5", "103.9"]),
    ("walker2d", DatasetKind::MediumReplay, ["81.8", "73.8", "76.8", "56.0", "89.9"]),
    ("halfcheetah", DatasetKind::MediumExpert, ["90.7", "86.7", "95.0", "90.0", "108.2"]),
    ("hopper", DatasetKind::MediumExpert, ["98.0", "91.5", "96.9", "111.1", "112.6"]),
    ("walker2d", DatasetKind::MediumExpert, ["110.1", "109.6", "109.1", "103.3", "115.2"]),
];

/// The published D4RL-v2 score of a comparison-suite `algo` (`td3bc`, `iql`, `cql`, `combo`,
/// `mobile`) on `task` and a dataset whose file name gives its kind; `None` where there is
/// none.
pub fn suite_v2(task: &str, dataset_label: &str, algo: &str) -> Option<&'static str> {
    let kind = DatasetKind::from_file_name(std::path::Path::new(dataset_label))?;
    let row = SUITE_V2.iter().find(|r| r.0 == task && r.1 == kind)?;
    let col = ["td3bc", "iql", "cql", "combo", "mobile"].iter().position(|&a| a == algo)?;
    Some(row.2[col]).filter(|v| !v.is_empty())
}

/// The published number printed beside ours: MAPLE's Table 2 ([`table_2`]) for its five
/// algorithms, the D4RL-v2 number ([`suite_v2`]) for the comparison suite.
pub fn published(task: &str, dataset_label: &str, algo: &str) -> Option<&'static str> {
    table_2(task, dataset_label, algo).or_else(|| suite_v2(task, dataset_label, algo))
}

#[cfg(test)]
mod tests;
