use super::*;

#[test]
fn a_section_is_replaced_between_its_markers_and_appended_when_missing() {
    let doc = "# R\n\nintro\n";
    let once = replace_section(doc, "campaign-x", "old body\n");
    assert_eq!(
        once,
        "# R\n\nintro\n\n<!-- BEGIN maple report campaign-x -->\nold body\n\
             <!-- END maple report campaign-x -->\n"
    );
    let more = format!("{once}\n## After\n");
    let twice = replace_section(&more, "campaign-x", "new body");
    assert!(twice.contains("new body") && !twice.contains("old body"), "{twice}");
    assert!(twice.starts_with("# R\n\nintro\n") && twice.ends_with("\n## After\n"), "{twice}");
    // Another section's markers are left alone.
    let other = replace_section(&twice, "campaign-y", "y");
    assert!(other.contains("new body") && other.contains("BEGIN maple report campaign-y"));
}

#[test]
fn links_are_relative_to_the_documents_folder() {
    let p = |s: &str| PathBuf::from(s);
    assert_eq!(
        relative_to(&p("docs/img/c/curves.png"), &p("docs/RESULTS.md")),
        p("img/c/curves.png")
    );
    assert_eq!(relative_to(&p("out/c.png"), &p("docs/RESULTS.md")), p("../out/c.png"));
    assert_eq!(relative_to(&p("c.png"), &p("R.md")), p("c.png"));
}

#[test]
fn headings_are_demoted_two_levels() {
    assert_eq!(demote("## A\ntext # not\n### B"), "#### A\ntext # not\n##### B\n");
}
