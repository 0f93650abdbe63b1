use super::*;
use DatasetKind::*;
use Preset::*;
use Scale::*;
use Task::*;

fn row(p: Preset, s: Scale, t: Task, k: DatasetKind) -> (usize, f32, f32, usize, f32) {
    let r = task_row(p, s, t, Some(k)).unwrap();
    (r.horizon, r.lambda, r.penalty_clip, r.epochs, r.lower_scale)
}

#[test]
fn official_table_rows() {
    for t in [Hopper, Walker2d] {
        for k in DatasetKind::ALL {
            assert_eq!(row(Official, Maple20, t, k), (10, 0.25, 20.0, 1000, 1.0));
        }
    }
    for k in [Random, Medium, MediumReplay] {
        assert_eq!(row(Official, Maple20, HalfCheetah, k), (10, 0.25, 20.0, 1000, 1.0));
    }
    assert_eq!(row(Official, Maple20, HalfCheetah, MediumExpert), (10, 5.0, 20.0, 2000, 1.2));
    // MAPLE-200.
    for k in DatasetKind::ALL {
        assert_eq!(row(Official, Maple200, Walker2d, k), (20, 0.25, 20.0, 1000, 1.0));
        assert_eq!(row(Official, Maple200, Hopper, k), (20, 1.0, 20.0, 1000, 1.0));
    }
    assert_eq!(row(Official, Maple200, HalfCheetah, Medium), (20, 0.25, 20.0, 1000, 1.0));
    assert_eq!(row(Official, Maple200, HalfCheetah, MediumReplay), (20, 0.25, 4.0, 1000, 1.0));
    assert_eq!(row(Official, Maple200, HalfCheetah, MediumExpert), (10, 5.0, 20.0, 2000, 1.2));
}

#[test]
fn paper_rows_and_unknown_kind() {
    assert_eq!(row(Paper, Maple20, Hopper, Medium), (10, 0.25, 40.0, 1000, 1.0));
    assert_eq!(row(Paper, Maple20, HalfCheetah, MediumExpert), (10, 4.0, 40.0, 1000, 1.0));
    assert_eq!(row(Paper, Maple200, Hopper, MediumExpert), (20, 1.0, 40.0, 1000, 1.0));
    assert_eq!(row(Paper, Maple200, HalfCheetah, MediumExpert), (10, 4.0, 40.0, 1000, 1.0));
    assert_eq!(row(Paper, Maple200, HalfCheetah, MediumReplay), (20, 0.25, 40.0, 1000, 1.0));
    // The kind matters only for halfcheetah.
    assert!(task_row(Paper, Maple20, Hopper, None).is_ok());
    let e = task_row(Official, Maple20, HalfCheetah, None).unwrap_err().to_string();
    assert!(e.contains("--kind"), "{e}");
}

#[test]
fn with_task_row_sets_the_fields_and_the_bound_scale() {
    let r = task_row(Official, Maple20, HalfCheetah, Some(MediumExpert)).unwrap();
    let c = RunConfig::official().with_task_row(r);
    let m = &c.model;
    assert_eq!((m.horizon, m.lambda, m.penalty_clip, c.schedule.epochs), (10, 5.0, 20.0, 2000));
    assert_eq!(m.reward_clip, RewardClip::Official { lower_scale: 1.2 });
    assert!(c.validate().is_ok());
}

#[test]
fn mopo_rows_and_config() {
    assert_eq!(mopo_row(Task::Hopper, DatasetKind::Medium), (5, 5.0));
    assert_eq!(mopo_row(Task::Walker2d, DatasetKind::MediumExpert), (1, 2.0));
    let c = mopo_config(&RunConfig::paper(), Task::HalfCheetah, DatasetKind::Random);
    assert_eq!((c.model.horizon, c.model.lambda), (5, 0.5));
    assert!(c.validate().is_ok());
    assert!(!c.model.state_clip);
    assert_eq!(c.model.reward_clip, RewardClip::None);
}
