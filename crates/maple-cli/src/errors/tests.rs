use super::*;
use anyhow::Context;

#[derive(Debug)]
struct Repeats(std::io::Error);
impl std::fmt::Display for Repeats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "/nonexistent.hdf5: cannot open: {}", self.0)
    }
}
impl std::error::Error for Repeats {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.0)
    }
}

#[test]
fn a_cause_that_repeats_what_was_said_is_left_out() {
    let io = std::io::Error::from(std::io::ErrorKind::NotFound);
    let e = anyhow::Error::new(Repeats(io));
    let r = render(&e);
    assert_eq!(r.lines().count(), 1, "{r}");
    assert!(r.starts_with("error: /nonexistent.hdf5: cannot open: "), "{r}");
    // The same repeated in a context line: the context, then the message once.
    let e = anyhow::Error::new(Repeats(std::io::Error::from(std::io::ErrorKind::NotFound)))
        .context("training maple into runs/x");
    let r = render(&e);
    assert_eq!(r.lines().count(), 2, "{r}");
    assert!(r.lines().nth(1).unwrap().starts_with("  caused by: /nonexistent.hdf5"), "{r}");
}

#[test]
fn causes_that_add_information_are_all_kept() {
    let e: anyhow::Result<()> = Err(anyhow::anyhow!("disk full")).context("writing metrics.csv");
    let e = e.context("training maple").unwrap_err();
    assert_eq!(
        render(&e),
        "error: training maple\n  caused by: writing metrics.csv\n  caused by: disk full\n"
    );
}
