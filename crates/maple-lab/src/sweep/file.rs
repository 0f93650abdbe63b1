//! Sweep files: a base `maple train` request and the axes it varies over.
//!
//! ```toml
//! dir = "runs/sweeps/demo"      # where the run directories go (default runs/sweeps/<file stem>)
//!
//! [base]                        # any `maple train` flag by its long name, without `--`
//! algo = "maple"
//! env = "hopper"
//! dataset = "data/hopper-medium.hdf5"
//! reduced = true                # a switch: true gives `--reduced`, false leaves it out
//! set = ["eval_max_steps=200"]  # `--set` assignments
//!
//! [axes]                        # lists; their Cartesian product (sorted keys, last fastest)
//! "set.horizon" = [5, 10]       # `set.K = v` is `--set K=v` (v in TOML syntax)
//! "set.lambda" = [1.0, 0.25]
//! seed = [0, 1, 2]
//!
//! [[zip]]                       # lists of one length that vary together (one table a group)
//! env = ["hopper", "walker2d"]
//! dataset = ["data/hopper-medium.hdf5", "data/walker2d-medium.hdf5"]
//!
//! [[exclude]]                   # a run matching every key of one entry is left out
//! "set.horizon" = 5
//! "set.lambda" = 0.25
//! ```
//!
//! An axis or zip key overrides the same key of `[base]`. `out`, `resume`, `until-epoch` and
//! `quiet` are the sweep's to set and are refused. Relative paths are relative to the directory
//! `maple sweep` runs in, as for `maple train`. Underscores and hyphens in flag names are the
//! same (`rollout_batch` = `rollout-batch`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use maple_env::Task;
use maple_train::RunError;
use maple_train::config::Algo;
use maple_train::offline::spec::TrainSpec;
use toml::Value;

use crate::LabError;

/// Flags the sweep sets itself.
const RESERVED: [&str; 4] = ["out", "resume", "until-epoch", "quiet"];

/// A parsed sweep file.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepFile {
    /// The file it was read from.
    pub path: PathBuf,
    /// Where the run directories go.
    pub dir: PathBuf,
    /// The base request (normalised keys).
    pub base: BTreeMap<String, Value>,
    /// Independent axes, in the sorted order of their keys (TOML tables read sorted).
    pub axes: Vec<(String, Vec<Value>)>,
    /// Zipped groups: each a list of (key, values) of one length.
    pub zips: Vec<Vec<(String, Vec<Value>)>>,
    /// Exclusions.
    pub exclude: Vec<BTreeMap<String, Value>>,
    /// Each axis and zip key's values as the file writes them (`1.0`, `0.25`, a string without
    /// its quotes), in the list's order: the labels of reports and figures.
    pub written: BTreeMap<String, Vec<String>>,
}

/// One run of a sweep: the values its axes take (normalised keys), the base filled in.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// Every key of the run (base and axes).
    pub values: BTreeMap<String, Value>,
    /// The keys an axis or zip set.
    pub varied: Vec<String>,
}

/// `rollout_batch` → `rollout-batch`; `set.k_x` keeps the setting's own spelling.
fn normalise(key: &str) -> String {
    match key.split_once('.') {
        Some((head, tail)) => format!("{}.{tail}", head.replace('_', "-")),
        None => key.replace('_', "-"),
    }
}

fn check_key(key: &str, place: &str) -> Result<(), String> {
    if RESERVED.contains(&key) {
        return Err(format!(
            "{place}: `{key}` is set by the sweep itself (run directories go in `dir`)"
        ));
    }
    if let Some((head, tail)) = key.split_once('.')
        && (head != "set" || tail.is_empty())
    {
        return Err(format!("{place}: `{key}`: only `set.<setting>` keys may have a dot"));
    }
    Ok(())
}

fn table<'a>(v: &'a Value, place: &str) -> Result<&'a toml::Table, String> {
    v.as_table().ok_or_else(|| format!("`{place}` must be a table"))
}

fn list(key: &str, v: &Value, place: &str) -> Result<Vec<Value>, String> {
    let items =
        v.as_array().ok_or_else(|| format!("{place}: `{key}` must be a list of values"))?.clone();
    if items.is_empty() {
        return Err(format!("{place}: `{key}` is an empty list (the sweep would have no runs)"));
    }
    Ok(items)
}

/// Numbers compare by value (`1` equals `1.0`); anything else as TOML values.
pub fn same(a: &Value, b: &Value) -> bool {
    let num = |v: &Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    match (num(a), num(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// The source text of every `[axes]` and `[[zip]]` list item, by normalised key: `1.0` stays
/// `1.0` (the parsed float would print `1`), a string loses its quotes. Keys the parser could
/// not span are left out (their values' own text stands in).
fn spellings(text: &str) -> BTreeMap<String, Vec<String>> {
    use toml::de::{DeTable, DeValue};
    let mut out = BTreeMap::new();
    let Ok(doc) = DeTable::parse(text) else { return out };
    let mut take = |table: &DeTable| {
        for (k, v) in table.iter() {
            if let DeValue::Array(items) = v.get_ref() {
                let spelled = items.iter().map(|item| match item.get_ref() {
                    DeValue::String(s) => Some(s.to_string()),
                    _ => text.get(item.span()).map(|t| t.trim().to_string()),
                });
                if let Some(values) = spelled.collect::<Option<Vec<String>>>() {
                    out.insert(normalise(k.get_ref()), values);
                }
            }
        }
    };
    for (k, v) in doc.get_ref().iter() {
        match (k.get_ref().as_ref(), v.get_ref()) {
            ("axes", DeValue::Table(t)) => take(t),
            ("zip", DeValue::Array(groups)) => {
                for g in groups.iter() {
                    if let DeValue::Table(t) = g.get_ref() {
                        take(t);
                    }
                }
            }
            _ => {}
        }
    }
    out
}

/// The keys varied so far (by `[axes]` and `[[zip]]` tables): each may be varied once.
#[derive(Default)]
struct Varied(Vec<String>);

impl Varied {
    /// The `(key, values)` lists of an axes or zip table at `place`, each key checked and noted.
    fn lists(&mut self, t: &toml::Table, place: &str) -> Result<Vec<(String, Vec<Value>)>, String> {
        let mut out = Vec::new();
        for (k, v) in t {
            let key = normalise(k);
            check_key(&key, place)?;
            if self.0.contains(&key) {
                return Err(format!(
                    "{place}: `{key}` is varied twice (an axis or zip key may appear once)"
                ));
            }
            self.0.push(key.clone());
            out.push((key.clone(), list(&key, v, place)?));
        }
        Ok(out)
    }
}

/// The `[[exclude]]` entries (normalised keys; none may be empty).
fn exclusions(x: &Value) -> Result<Vec<BTreeMap<String, Value>>, String> {
    let entries = x.as_array().ok_or("`exclude` must be an array of tables ([[exclude]])")?;
    let mut out = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        let place = format!("[[exclude]] #{}", i + 1);
        let entry: BTreeMap<String, Value> =
            table(e, &place)?.iter().map(|(k, v)| (normalise(k), v.clone())).collect();
        if entry.is_empty() {
            return Err(format!("{place} is empty (it would exclude every run)"));
        }
        out.push(entry);
    }
    Ok(out)
}

impl SweepFile {
    /// Reads and checks `path`.
    pub fn read(path: &Path) -> Result<SweepFile, LabError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| LabError::io(path, "reading the sweep file", e))?;
        SweepFile::parse(&text, path)
    }

    /// Parses the text of a sweep file read from `path`.
    pub fn parse(text: &str, path: &Path) -> Result<SweepFile, LabError> {
        SweepFile::parse_text(text, path)
            .map_err(|reason| LabError::SweepFile { path: path.to_path_buf(), reason })
    }

    fn parse_text(text: &str, path: &Path) -> Result<SweepFile, String> {
        let root: toml::Table = toml::from_str(text).map_err(|e| format!("not valid TOML: {e}"))?;
        for k in root.keys() {
            if !["dir", "base", "axes", "zip", "exclude"].contains(&k.as_str()) {
                return Err(format!(
                    "unknown top-level key `{k}` (expected dir, base, axes, zip, exclude)"
                ));
            }
        }
        let dir = match root.get("dir") {
            Some(v) => PathBuf::from(v.as_str().ok_or("`dir` must be a string")?),
            None => {
                let stem = path.file_stem().map(|s| s.to_string_lossy().to_string());
                PathBuf::from("runs/sweeps").join(stem.unwrap_or_else(|| "sweep".into()))
            }
        };
        let mut base = BTreeMap::new();
        if let Some(b) = root.get("base") {
            for (k, v) in table(b, "base")? {
                let key = normalise(k);
                check_key(&key, "[base]")?;
                base.insert(key, v.clone());
            }
        }
        let mut varied = Varied::default();
        let mut axes = Vec::new();
        if let Some(a) = root.get("axes") {
            axes = varied.lists(table(a, "axes")?, "[axes]")?;
        }
        let mut zips = Vec::new();
        if let Some(z) = root.get("zip") {
            let groups = z.as_array().ok_or("`zip` must be an array of tables ([[zip]])")?;
            for (i, g) in groups.iter().enumerate() {
                let place = format!("[[zip]] #{}", i + 1);
                let group = varied.lists(table(g, &place)?, &place)?;
                if let Some((k0, v0)) = group.first()
                    && let Some((k, v)) = group.iter().find(|(_, v)| v.len() != v0.len())
                {
                    return Err(format!(
                        "{place}: `{k}` has {} values but `{k0}` has {}: zipped lists must \
                         have one length",
                        v.len(),
                        v0.len()
                    ));
                }
                if !group.is_empty() {
                    zips.push(group);
                }
            }
        }
        let exclude = match root.get("exclude") {
            Some(x) => exclusions(x)?,
            None => Vec::new(),
        };
        let written = spellings(text);
        Ok(SweepFile { path: path.to_path_buf(), dir, base, axes, zips, exclude, written })
    }

    /// Every run of the sweep, in order (the last axis varies fastest; zipped groups after the
    /// axes), exclusions removed.
    pub fn points(&self) -> Vec<Point> {
        // Each dimension: the keys it sets and, per index, their values.
        let mut dims: Vec<Vec<Vec<(String, Value)>>> = Vec::new();
        for (k, vs) in &self.axes {
            dims.push(vs.iter().map(|v| vec![(k.clone(), v.clone())]).collect());
        }
        for group in &self.zips {
            let n = group[0].1.len();
            dims.push(
                (0..n)
                    .map(|i| group.iter().map(|(k, vs)| (k.clone(), vs[i].clone())).collect())
                    .collect(),
            );
        }
        let varied: Vec<String> =
            dims.iter().flat_map(|d| d[0].iter().map(|(k, _)| k.clone())).collect();
        let total: usize = dims.iter().map(Vec::len).product();
        let mut out = Vec::with_capacity(total);
        for mut flat in 0..total {
            let mut values = self.base.clone();
            let mut pick = vec![0; dims.len()];
            for (d, dim) in dims.iter().enumerate().rev() {
                pick[d] = flat % dim.len();
                flat /= dim.len();
            }
            for (d, dim) in dims.iter().enumerate() {
                for (k, v) in &dim[pick[d]] {
                    values.insert(k.clone(), v.clone());
                }
            }
            let excluded = self
                .exclude
                .iter()
                .any(|e| e.iter().all(|(k, v)| values.get(k).is_some_and(|x| same(x, v))));
            if !excluded {
                out.push(Point { values, varied: varied.clone() });
            }
        }
        out
    }
}

impl Point {
    /// The run's choices: every key through [`TrainSpec::set`] (the one setter of
    /// `maple_rs.train`'s keywords too); `env` and `dataset` are required, `algo` defaults to
    /// `maple` as for `maple train`.
    pub fn spec(&self) -> Result<TrainSpec, RunError> {
        for k in ["env", "dataset"] {
            if !self.values.contains_key(k) {
                return Err(RunError::Setting {
                    key: k.into(),
                    reason: format!("`{k}` is required (in [base], an axis or a zip)"),
                });
            }
        }
        let mut spec = TrainSpec::new(Algo::Maple, Task::Hopper, "");
        for (k, v) in &self.values {
            spec.set(k, v)?;
        }
        Ok(spec)
    }

    /// `key=value` of the varied keys (`horizon=5 lambda=1 seed=0`), for listings.
    pub fn label(&self) -> String {
        let show = |v: &Value| match v {
            Value::String(s) => Path::new(s)
                .file_stem()
                .map_or_else(|| s.clone(), |x| x.to_string_lossy().to_string()),
            other => other.to_string(),
        };
        self.varied
            .iter()
            .filter_map(|k| {
                let name = k.strip_prefix("set.").unwrap_or(k);
                self.values.get(k).map(|v| format!("{name}={}", show(v)))
            })
            .collect::<Vec<_>>()
            .join(" ")
    }
}

#[cfg(test)]
mod tests;
