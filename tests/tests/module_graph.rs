//! The runtime's module graph has no cycles, and `ARCHITECTURE.md` ("Module graph")
//! shows it as it is.
//!
//! An edge `a -> b` is a `crate::b` path (in a `use`, a type or a call; `$crate::b` in a
//! macro) in the source of top-level module `a` (`runtime/src/a.rs` or
//! `runtime/src/a/**`), outside comments and outside `#[cfg(test)]` modules. Edges
//! inside one module (`super::`) do not count.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

type Graph = BTreeMap<String, BTreeSet<String>>;

/// Modules the document leaves out of its graph: test support, which reaches into
/// everything (it still counts for the cycle check).
const UNDOCUMENTED: &[&str] = &["fuzzing"];

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The source without comments and without `#[cfg(test)] mod ... { ... }` blocks.
fn code_lines(src: &str) -> String {
    let mut out = String::new();
    let mut lines = src.lines().peekable();
    while let Some(line) = lines.next() {
        let t = line.trim_start();
        if t == "#[cfg(test)]" && lines.peek().is_some_and(|n| n.trim_start().starts_with("mod ")) {
            // Skip to the brace that closes the module (comments and strings in test code
            // do not hold unbalanced braces in this crate; the check below would show it).
            let mut depth = 0i32;
            let mut opened = false;
            for l in lines.by_ref() {
                for c in l.chars() {
                    match c {
                        '{' => {
                            depth += 1;
                            opened = true;
                        }
                        '}' => depth -= 1,
                        _ => {}
                    }
                }
                if opened && depth <= 0 {
                    break;
                }
            }
            continue;
        }
        if t.starts_with("//") {
            continue;
        }
        let code = match line.find("//") {
            // A `//` after code: cut unless it sits inside a string (`"http://"`).
            Some(i) if line[..i].matches('"').count() % 2 == 0 => &line[..i],
            _ => line,
        };
        out.push_str(code);
        out.push('\n');
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The top-level modules a piece of code names through `crate::`.
fn crate_paths(code: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        let before = rest[..i].chars().next_back();
        rest = &rest[i + "crate::".len()..];
        if before.is_some_and(|c| is_ident(c)) {
            continue; // e.g. `f2m_crate::`
        }
        if let Some(group) = rest.strip_prefix('{') {
            // `crate::{a::X, b, c::{..}}`: the first segment of each top-level item.
            let mut depth = 0;
            let mut item_start = true;
            for (k, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => item_start = true,
                    c if item_start && is_ident(c) => {
                        let name: String = group[k..].chars().take_while(|&c| is_ident(c)).collect();
                        found.insert(name);
                        item_start = false;
                    }
                    _ => {}
                }
            }
        } else {
            let name: String = rest.chars().take_while(|&c| is_ident(c)).collect();
            if !name.is_empty() {
                found.insert(name);
            }
        }
    }
    found
}

fn runtime_graph() -> Graph {
    let src = f2m_tests::workspace_root().join("runtime").join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut graph = Graph::new();
    let mut modules = BTreeSet::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let top = rel.components().next().unwrap().as_os_str().to_string_lossy().trim_end_matches(".rs").to_string();
        if top == "lib" {
            continue;
        }
        modules.insert(top.clone());
        let deps = crate_paths(&code_lines(&std::fs::read_to_string(f).unwrap()));
        let entry = graph.entry(top.clone()).or_default();
        entry.extend(deps.into_iter().filter(|d| *d != top));
    }
    // Only modules count (`crate::include_table!`-style items at the root do not).
    for deps in graph.values_mut() {
        deps.retain(|d| modules.contains(d));
    }
    graph
}

/// A cycle, if there is one (depth-first search).
fn find_cycle(graph: &Graph) -> Option<Vec<String>> {
    fn visit(n: &str, g: &Graph, state: &mut BTreeMap<String, u8>, stack: &mut Vec<String>) -> Option<Vec<String>> {
        match state.get(n) {
            Some(2) => return None,
            Some(1) => {
                let at = stack.iter().position(|s| s == n).unwrap();
                let mut cycle = stack[at..].to_vec();
                cycle.push(n.to_string());
                return Some(cycle);
            }
            _ => {}
        }
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for d in g.get(n).into_iter().flatten() {
            if let Some(c) = visit(d, g, state, stack) {
                return Some(c);
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if let Some(c) = visit(n, graph, &mut state, &mut Vec::new()) {
            return Some(c);
        }
    }
    None
}

/// The graph as `ARCHITECTURE.md` writes it: `module -> a, b` (leaves: `module`).
fn render(graph: &Graph) -> String {
    let mut s = String::new();
    for (m, deps) in graph.iter().filter(|(m, _)| !UNDOCUMENTED.contains(&m.as_str())) {
        if deps.is_empty() {
            s.push_str(&format!("{m}\n"));
        } else {
            s.push_str(&format!("{m} -> {}\n", deps.iter().cloned().collect::<Vec<_>>().join(", ")));
        }
    }
    s
}

#[test]
fn runtime_modules_form_no_cycle() {
    let graph = runtime_graph();
    assert!(graph.contains_key("lens") && graph.contains_key("table"), "{graph:?}");
    if let Some(c) = find_cycle(&graph) {
        panic!("module cycle: {}", c.join(" -> "));
    }
    // The leaves the layering rests on.
    for leaf in ["hash", "checksum", "clock"] {
        assert!(graph[leaf].is_empty(), "{leaf} must use no other module: {:?}", graph[leaf]);
    }
    assert!(!graph["table"].contains("remap"), "the table container names no entry type's module");
}

#[test]
fn architecture_md_shows_the_module_graph() {
    let doc = std::fs::read_to_string(f2m_tests::workspace_root().join("ARCHITECTURE.md")).unwrap();
    let start = doc.find("<!-- module-graph -->").expect("ARCHITECTURE.md: no `<!-- module-graph -->` marker");
    let block = &doc[start..];
    let open = block.find("```\n").unwrap() + 4;
    let close = open + block[open..].find("```").unwrap();
    let written = &block[open..close];
    let want = render(&runtime_graph());
    assert_eq!(
        written, want,
        "ARCHITECTURE.md's module graph is out of date; the code's graph is:\n{want}"
    );
}

#[test]
fn paths_are_read_from_uses_groups_and_macros() {
    let code = code_lines(
        "use crate::a::X;\nuse crate::{b::Y, c, d::{e, f}};\n// use crate::g;\nlet x = $crate::h::Z; // crate::i\nfoo_crate::j;\n#[cfg(test)]\nmod tests {\n    use crate::k;\n}\n",
    );
    let want: BTreeSet<String> = ["a", "b", "c", "d", "h"].iter().map(|s| s.to_string()).collect();
    assert_eq!(crate_paths(&code), want);
}
