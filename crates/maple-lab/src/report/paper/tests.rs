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
