use super::*;
use clap::Parser;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: ContextArgs,
}

fn args(flags: &[&str]) -> ContextArgs {
    Cli::parse_from(["maple", "runs/r"].iter().chain(flags)).args
}

#[test]
fn the_disturbance_follows_the_mode_unless_a_flag_names_it() {
    let fresh = disturbance_of(&args(&[]), Mode::Fresh).unwrap();
    assert_eq!((fresh.at, fresh.kind), (vec![200, 400, 600], DisturbKind::Zeros));
    let a = args(&["--reference"]);
    let reference = disturbance_of(&a, Mode::Reference).unwrap();
    assert_eq!(reference.at, [201, 401, 601]);
    assert_eq!(reference.kind, DisturbKind::Constant(-4.0));
    assert!(reference.zero_last_action);
    let a = args(&["--reference", "--disturb", "5,9", "--disturb-kind", "constant:0.5"]);
    let given = disturbance_of(&a, Mode::Reference).unwrap();
    assert_eq!((given.at, given.kind), (vec![5, 9], DisturbKind::Constant(0.5)));
    assert!(given.zero_last_action, "the mode's, not a flag's");
    assert_eq!(disturb_kind_of("random").unwrap(), DisturbKind::Random);
    for bad in ["constant:", "constant:x", "constant:inf", "minus", "Constant:-4"] {
        let e = disturb_kind_of(bad).unwrap_err().to_string();
        assert!(e.contains("constant:V"), "{bad}: {e}");
    }
    assert_eq!(args(&[]).episodes.unwrap_or(Mode::Fresh.episodes()), 1);
    assert_eq!(args(&["--reference"]).episodes.unwrap_or(Mode::Reference.episodes()), 20);
}
