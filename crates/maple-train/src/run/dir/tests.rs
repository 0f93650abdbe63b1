use super::*;

#[test]
fn checkpoint_folders_sort_by_name() {
    assert_eq!(checkpoint_name(12), "epoch-0012");
    assert!(checkpoint_name(9) < checkpoint_name(10));
}
