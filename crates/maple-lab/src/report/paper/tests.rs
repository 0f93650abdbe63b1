use super::*;

#[test]
fn table_2_cells() {
    assert_eq!(table_2("walker2d", "walker2d-medium-replay", "maple"), Some("76.7 ± 3.8"));
    assert_eq!(table_2("walker2d", "walker2d_mixed", "mopo"), Some("39.0 ± 9.6"));
    assert_eq!(table_2("halfcheetah", "halfcheetah-medium-v2", "sac-offline"), Some("-4.3"));
    assert_eq!(table_2("hopper", "hopper-medium", "maple"), None);
    assert_eq!(table_2("walker2d", "walker2d-medium", "mopo-loose"), None);
    assert_eq!(table_2("walker2d", "walker2d-quickstart", "maple"), None);
    assert_eq!(table_2("walker2d", "walker2d-medium-v2", "varibad-maple"), Some("81.1 ± 1.2"));
    assert_eq!(table_2("halfcheetah", "halfcheetah-random", "varibad"), Some("37.8 ± 0.2"));
}

#[test]
fn the_comparison_suites_published_v2_cells() {
    // docs/ALGORITHM.md's table (ADMPO Table 1; IQL's own Table 1).
    assert_eq!(suite_v2("walker2d", "walker2d-medium-replay-v2", "td3bc"), Some("81.8"));
    assert_eq!(suite_v2("walker2d", "walker2d-medium-replay", "iql"), Some("73.8"));
    assert_eq!(suite_v2("hopper", "hopper-medium", "cql"), Some("61.9"));
    assert_eq!(suite_v2("halfcheetah", "halfcheetah-medium-expert", "combo"), Some("90.0"));
    assert_eq!(suite_v2("hopper", "hopper-random", "mobile"), Some("31.9"));
    // IQL reports no random datasets; unknown kinds and other algorithms have no cell.
    assert_eq!(suite_v2("hopper", "hopper-random", "iql"), None);
    assert_eq!(suite_v2("walker2d", "walker2d-quickstart", "td3bc"), None);
    assert_eq!(suite_v2("walker2d", "walker2d-medium", "maple"), None);
    // `published` takes MAPLE's Table 2 first, then the suite's.
    assert_eq!(published("walker2d", "walker2d-medium-replay", "maple"), Some("76.7 ± 3.8"));
    assert_eq!(published("walker2d", "walker2d-medium-replay", "mobile"), Some("89.9"));
}
