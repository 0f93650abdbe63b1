use super::reads_back;
use serde_json::json;

/// An f32 field stored as `0.0003` reads back through the text exactly as stored.
#[test]
fn f32_fields_compare_as_their_printed_text() {
    #[derive(serde::Serialize, serde::Deserialize)]
    struct C {
        lr: f32,
    }
    let stored: serde_json::Value = serde_json::from_str(r#"{"lr":0.0003}"#).unwrap();
    let c: C = serde_json::from_value(stored.clone()).unwrap();
    let again: serde_json::Value =
        serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert!(reads_back(&stored, &again));
    assert!(!reads_back(&stored, &serde_json::to_value(&c).unwrap()), "widened f64 differs");
}

#[test]
fn stored_values_must_read_back_but_new_fields_may_be_added() {
    let stored = json!({"lr": 0.0003, "head": {"min": -5.0}});
    assert!(reads_back(&stored, &json!({"lr": 0.0003, "head": {"min": -5.0}, "new": 1})));
    assert!(!reads_back(&stored, &json!({"lr": 0.0004, "head": {"min": -5.0}})));
    assert!(!reads_back(&stored, &json!({"lr": 0.0003, "head": {"min": -4.0}})));
    assert!(!reads_back(&stored, &json!({"head": {"min": -5.0}})));
}
