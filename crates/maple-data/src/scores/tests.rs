use super::*;

#[test]
fn task_names_and_scores() {
    assert_eq!(Task::from_dataset_name("hopper-medium-v2"), Some(Task::Hopper));
    assert_eq!(Task::from_dataset_name("walker_mixed"), Some(Task::Walker2d));
    assert_eq!(Task::from_dataset_name("HalfCheetah_medium_expert"), Some(Task::HalfCheetah));
    assert_eq!(Task::from_dataset_name("pen-human-v1"), None);
    let (lo, hi) = Task::Hopper.d4rl_ref_scores();
    assert!((normalized_score(hi, lo, hi) - 100.0).abs() < 1e-12);
    assert!(normalized_score(lo, lo, hi).abs() < 1e-12);
}
