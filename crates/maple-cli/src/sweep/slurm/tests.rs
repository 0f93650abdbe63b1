use super::*;

#[test]
fn squeue_lines_of_an_array_are_mapped_to_tasks() {
    let text =
        "12_0 COMPLETED\n12_1 FAILED\n12_[3-4%2] PENDING\n12_[6,8-9] PENDING\n13_0 RUNNING\n";
    let v = parse_queue(text, "12");
    let want: Vec<(usize, String)> = [
        (0, "COMPLETED"),
        (1, "FAILED"),
        (3, "PENDING"),
        (4, "PENDING"),
        (6, "PENDING"),
        (8, "PENDING"),
        (9, "PENDING"),
    ]
    .iter()
    .map(|(i, s)| (*i, s.to_string()))
    .collect();
    assert_eq!(v, want);
    assert_eq!(quote("a'b"), r"'a'\''b'");
}
