//! The workspace's module layout rule: within a crate, no two source files depend on each other
//! in a loop. A file depends on another when it names one of its items by a `crate::…` or
//! `super::…` path (in a `use` or inline); a module's own submodules and its parent are not
//! counted (a parent declares and re-exports its children, a child may use its parent's items).
//! Test files (`tests.rs`, `tests/`) and inline `#[cfg(test)] mod tests` blocks are left out.
//! And one layout for a module with submodules: `a.rs` beside `a/`, never `a/mod.rs`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module's path inside its crate (`["run", "record"]`; the crate root is empty).
type Module = Vec<String>;

fn module_of(src: &Path, file: &Path) -> Module {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let mut m: Module = rel.iter().map(|c| c.to_string_lossy().into_owned()).collect();
    if matches!(m.last().map(String::as_str), Some("lib" | "main" | "mod")) {
        m.pop();
    }
    m
}

fn source_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if p.is_dir() {
            if name != "tests" {
                source_files(&p, out);
            }
        } else if name.ends_with(".rs") && name != "tests.rs" {
            out.push(p);
        }
    }
}

/// The code of `text` without comments and without its inline test module.
fn code(text: &str) -> String {
    let body = text.split("#[cfg(test)]\nmod tests {").next().unwrap_or_default();
    body.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .map(|l| l.split(" // ").next().unwrap_or_default())
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every `crate::a::b…` and `super::…` path in `code`, with `use` groups expanded
/// (`crate::a::{b, c::D}` gives `a::b` and `a::c::D`), resolved against `here`.
fn paths(text: &str, here: &Module) -> Vec<Module> {
    let mut out = Vec::new();
    for (start, word) in [("crate::", true), ("super::", false)] {
        let mut from = 0;
        while let Some(k) = text[from..].find(start) {
            let at = from + k;
            from = at + start.len();
            let before = text[..at].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            // `super` is the parent of the module the file is (for `a/mod.rs` and `a.rs`
            // alike: `a`'s parent).
            let mut base: Module = if word {
                Vec::new()
            } else {
                let mut b = here.clone();
                b.pop();
                b
            };
            let rest = &text[from..];
            let mut head = String::new();
            for c in rest.chars() {
                if c.is_alphanumeric() || c == '_' || c == ':' {
                    head.push(c);
                } else {
                    break;
                }
            }
            base.extend(head.split("::").filter(|s| !s.is_empty()).map(str::to_string));
            let after = &rest[head.len()..];
            if head.ends_with("::") && after.starts_with('{') {
                let group = &after[1..after.find('}').unwrap_or(after.len())];
                for item in group.split(',') {
                    let mut m = base.clone();
                    m.extend(
                        item.trim()
                            .split("::")
                            .map(|s| s.trim_matches(|c: char| !c.is_alphanumeric() && c != '_'))
                            .filter(|s| !s.is_empty())
                            .map(str::to_string),
                    );
                    out.push(m);
                }
            } else {
                out.push(base);
            }
        }
    }
    out
}

/// The longest prefix of `path` that is a module with a file.
fn owner<'a>(path: &Module, modules: &'a BTreeSet<Module>) -> Option<&'a Module> {
    (0..=path.len()).rev().find_map(|k| modules.get(&path[..k].to_vec()))
}

fn nested(a: &Module, b: &Module) -> bool {
    a.starts_with(b) || b.starts_with(a)
}

/// The dependency loops of one crate: each a set of two or more modules that reach each
/// other (strongly connected components).
fn loops(src: &Path) -> Vec<Vec<Module>> {
    let mut files = Vec::new();
    source_files(src, &mut files);
    let modules: BTreeSet<Module> = files.iter().map(|f| module_of(src, f)).collect();
    let mut deps: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for f in &files {
        let here = module_of(src, f);
        let text = std::fs::read_to_string(f).unwrap();
        let d = deps.entry(here.clone()).or_default();
        for p in paths(&code(&text), &here) {
            if let Some(to) = owner(&p, &modules)
                && !nested(&here, to)
            {
                d.insert(to.clone());
            }
        }
    }
    // Reachability by repeated expansion (the crates have < 100 files).
    let reach = |from: &Module| {
        let mut seen = BTreeSet::new();
        let mut stack = vec![from.clone()];
        while let Some(m) = stack.pop() {
            for n in deps.get(&m).into_iter().flatten() {
                if seen.insert(n.clone()) {
                    stack.push(n.clone());
                }
            }
        }
        seen
    };
    let all: BTreeMap<Module, BTreeSet<Module>> =
        modules.iter().map(|m| (m.clone(), reach(m))).collect();
    let mut out: Vec<Vec<Module>> = Vec::new();
    for m in &modules {
        let comp: Vec<Module> = modules
            .iter()
            .filter(|n| all[m].contains(*n) && all[*n].contains(m))
            .cloned()
            .collect();
        if comp.len() > 1 && !out.iter().any(|c| c.contains(m)) {
            out.push(comp);
        }
    }
    out
}

/// The workspace's crates folder and each crate's `(name, src/)`.
fn crate_sources() -> (PathBuf, Vec<(String, PathBuf)>) {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out: Vec<(String, PathBuf)> = std::fs::read_dir(&crates)
        .unwrap()
        .flatten()
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path().join("src")))
        .filter(|(_, src)| src.is_dir())
        .collect();
    out.sort();
    (crates, out)
}

#[test]
fn no_two_source_files_of_a_crate_depend_on_each_other_in_a_loop() {
    let mut found = Vec::new();
    for (name, src) in crate_sources().1 {
        for comp in loops(&src) {
            let names: Vec<String> = comp
                .iter()
                .map(|m| if m.is_empty() { "(root)".into() } else { m.join("::") })
                .collect();
            found.push(format!("{name}: {}", names.join(" ↔ ")));
        }
    }
    assert!(found.is_empty(), "dependency loops between source files:\n{}", found.join("\n"));
}

#[test]
fn a_module_with_submodules_is_a_file_beside_its_folder() {
    let (crates, sources) = crate_sources();
    let mut found = Vec::new();
    for (_, src) in sources {
        let mut files = Vec::new();
        source_files(&src, &mut files);
        for f in files {
            if f.file_name().is_some_and(|n| n == "mod.rs") {
                found.push(f.strip_prefix(&crates).unwrap().display().to_string());
            }
        }
    }
    found.sort();
    assert!(
        found.is_empty(),
        "move these to `<folder>.rs` beside the folder:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_loop_finder_finds_a_loop_and_ignores_parent_and_child() {
    let dir = std::env::temp_dir().join(format!("maple-layout-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("a")).unwrap();
    std::fs::write(dir.join("lib.rs"), "mod a;\nmod b;\npub use a::X;\n").unwrap();
    std::fs::write(dir.join("a/mod.rs"), "mod c;\npub use c::Y;\npub struct X;\n").unwrap();
    std::fs::write(dir.join("a/c.rs"), "use super::X;\npub struct Y;\n").unwrap();
    std::fs::write(dir.join("b.rs"), "use crate::a::{X, c::Y};\n").unwrap();
    assert!(loops(&dir).is_empty(), "{:?}", loops(&dir));
    // c names b inline (not in a comment): a loop b → a::c → b.
    std::fs::write(dir.join("a/c.rs"), "// crate::b is fine here\nfn f() { crate::b::g() }\n")
        .unwrap();
    let found = loops(&dir);
    let want = vec![vec!["a".to_string(), "c".to_string()], vec!["b".to_string()]];
    assert_eq!(found, vec![want]);
    std::fs::remove_dir_all(&dir).unwrap();
}
