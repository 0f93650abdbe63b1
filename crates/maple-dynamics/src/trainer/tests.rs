use super::*;

#[test]
fn lowest_picks_the_smallest_in_order() {
    assert_eq!(lowest(&[3.0, 1.0, 2.0, 1.0, 0.5], 3), vec![4, 1, 3]);
}
