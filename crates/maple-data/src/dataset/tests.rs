use super::*;

#[test]
fn counting_matches_d4rl_including_the_post_terminal_quirk() {
    // Limit 4: rows 3 and 7 time out; a terminal at row 9 makes the next episode time out
    // after 3 rows (rows 10..=12), as d4rl.qlearning_dataset does.
    let mut term = vec![false; 16];
    term[9] = true;
    let t = count_timeouts(&term, 4);
    let idx: Vec<usize> = t.iter().enumerate().filter(|(_, b)| **b).map(|(i, _)| i).collect();
    assert_eq!(idx, vec![3, 7, 12]);
    // 1000-step counting over 2500 rows: timeouts at 999 and 1999.
    let t = count_timeouts(&vec![false; 2500], 1000);
    let idx: Vec<usize> = t.iter().enumerate().filter(|(_, b)| **b).map(|(i, _)| i).collect();
    assert_eq!(idx, vec![999, 1999]);
}

#[test]
fn version_suffix() {
    assert_eq!(version_from_name("hopper-medium-v2").as_deref(), Some("v2"));
    assert_eq!(version_from_name("hopper_medium"), None);
    assert_eq!(version_from_name("mujoco/hopper/medium-v0").as_deref(), Some("v0"));
}
