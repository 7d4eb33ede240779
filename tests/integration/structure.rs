//! The code's shape, checked: `docs/artifacts.md` lists exactly the arrays and attributes of
//! every artifact family in `src/schema`; no module of `sdt` or `sdt-engine` imports, through a
//! chain of others, itself; no file in `src/` is over 800 lines.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A table's rows, each row's cells.
type Rows = Vec<Vec<String>>;

/// `## NAME` section → (array rows, attribute rows).
fn doc_tables(text: &str) -> BTreeMap<String, (Rows, Rows)> {
    let mut out: BTreeMap<String, (Rows, Rows)> = BTreeMap::new();
    let mut section: Option<String> = None;
    let mut table: Option<&'static str> = None;
    for line in text.lines() {
        if let Some(h) = line.strip_prefix("## ") {
            section = Some(h.trim().to_string());
            table = None;
            continue;
        }
        let Some(sec) = &section else { continue };
        if !line.starts_with('|') {
            table = None;
            continue;
        }
        let cells: Vec<String> = line
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().to_string())
            .collect();
        match cells[0].as_str() {
            "array" => table = Some("array"),
            "attribute" => table = Some("attribute"),
            c if c.starts_with("---") => {}
            _ => {
                let entry = out.entry(sec.clone()).or_default();
                match table {
                    Some("array") => entry.0.push(cells),
                    Some("attribute") => entry.1.push(cells),
                    _ => {}
                }
            }
        }
    }
    out
}

fn unquote(cell: &str) -> String {
    cell.trim_matches('`').to_string()
}

#[test]
fn artifacts_md_lists_exactly_each_familys_arrays_and_attributes() {
    let text = std::fs::read_to_string(root().join("docs/artifacts.md")).unwrap();
    let docs = doc_tables(&text);
    let families = sdt::schema::families();
    let typed: BTreeSet<String> = families.iter().map(|(t, _, _)| t.to_string()).collect();
    let documented: BTreeSet<String> = docs.keys().cloned().collect();
    assert_eq!(
        typed, documented,
        "families in src/schema vs sections of docs/artifacts.md"
    );
    for (ty, attrs, arrays) in &families {
        let (doc_arrays, doc_attrs) = &docs[&ty.to_string()];
        let want: BTreeSet<String> = attrs.iter().cloned().collect();
        let have: BTreeSet<String> = doc_attrs.iter().map(|r| unquote(&r[0])).collect();
        assert_eq!(
            want, have,
            "attributes of `{ty}`: the type's fields vs the docs' table"
        );
        let want: BTreeMap<String, String> = arrays
            .iter()
            .map(|a| {
                (
                    a.name.to_string(),
                    format!("{} [{}]", a.dtype, a.dims.join(", ")),
                )
            })
            .collect();
        let have: BTreeMap<String, String> = doc_arrays
            .iter()
            .map(|r| (unquote(&r[0]), unquote(&r[1])))
            .collect();
        assert_eq!(want, have, "arrays of `{ty}` (name → dtype [dims])");
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level module a file of `src_dir` belongs to (`None`: the crate root).
fn top_module(src_dir: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src_dir).unwrap();
    let first = rel
        .components()
        .next()?
        .as_os_str()
        .to_string_lossy()
        .to_string();
    let name = first.trim_end_matches(".rs").to_string();
    (name != "lib" && name != "main").then_some(name)
}

/// Top-level module → the top-level modules it names as `crate::NAME` (outside `#[cfg(test)]`
/// modules and comments).
fn module_graph(src_dir: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src_dir, &mut files);
    // Files that are `#[cfg(test)] mod NAME;` of their parent are tests, not the module graph.
    let mut test_only: BTreeSet<PathBuf> = BTreeSet::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let lines: Vec<&str> = text.lines().map(str::trim).collect();
        for w in lines.windows(2) {
            if w[0] == "#[cfg(test)]"
                && let Some(name) = w[1].strip_prefix("mod ").and_then(|r| r.strip_suffix(';'))
            {
                let dir = f.with_extension("");
                test_only.insert(dir.join(format!("{name}.rs")));
            }
        }
    }
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in files.iter().filter(|f| !test_only.contains(*f)) {
        let Some(m) = top_module(src_dir, f) else {
            continue;
        };
        let text = std::fs::read_to_string(f).unwrap();
        let code = text.split("#[cfg(test)]").next().unwrap_or_default();
        let deps = g.entry(m.clone()).or_default();
        for line in code.lines() {
            let line = line.split("//").next().unwrap_or_default();
            for part in line.split("crate::").skip(1) {
                let name: String = part
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() && name != m && name.chars().next().unwrap().is_lowercase() {
                    deps.insert(name);
                }
            }
        }
    }
    g
}

fn find_cycle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        g: &BTreeMap<String, BTreeSet<String>>,
        n: &str,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(n) {
            Some(2) => return None,
            Some(1) => {
                let i = path.iter().position(|p| p == n).unwrap();
                let mut c = path[i..].to_vec();
                c.push(n.to_string());
                return Some(c);
            }
            _ => {}
        }
        state.insert(n.to_string(), 1);
        path.push(n.to_string());
        for d in g.get(n).into_iter().flatten() {
            if let Some(c) = visit(g, d, state, path) {
                return Some(c);
            }
        }
        path.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in g.keys() {
        if let Some(c) = visit(g, n, &mut state, &mut Vec::new()) {
            return Some(c);
        }
    }
    None
}

#[test]
fn the_module_graphs_have_no_cycles() {
    for dir in ["src", "engine/src"] {
        let g = module_graph(&root().join(dir));
        assert!(g.len() > 3, "{dir}: found modules {g:?}");
        if let Some(c) = find_cycle(&g) {
            panic!(
                "{dir}: modules import each other in a cycle: {}",
                c.join(" → ")
            );
        }
    }
}

#[test]
fn the_cycle_check_finds_a_cycle() {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    g.entry("a".into()).or_default().insert("b".into());
    g.entry("b".into()).or_default().insert("c".into());
    g.entry("c".into()).or_default().insert("a".into());
    assert_eq!(find_cycle(&g).unwrap(), ["a", "b", "c", "a"]);
    g.get_mut("c").unwrap().clear();
    assert!(find_cycle(&g).is_none());
}

#[test]
fn no_file_in_src_is_over_800_lines() {
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    let long: Vec<(String, usize)> = files
        .iter()
        .map(|f| {
            (
                f.display().to_string(),
                std::fs::read_to_string(f).unwrap().lines().count(),
            )
        })
        .filter(|(_, n)| *n > 800)
        .collect();
    assert!(long.is_empty(), "files over 800 lines: {long:?}");
}
