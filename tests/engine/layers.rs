//! The crate's layers point one way: a rule over the source tree, checked on every test run.
//!
//! Each top-level module of `src/engine` and of `src/service` may name (as `crate::engine::X`,
//! `crate::service::X`) only the modules below it. The engine never names the service or the
//! command line, the renderer never names the fit, and no two modules of one layer name each
//! other in a cycle. Comments and unit tests are skipped, so a doc link to a higher module is fine;
//! code is not.
//!
//! Limits: a textual rule over `use` paths and qualified names, not the compiler's resolution; a
//! path spelled through `super::super::` across top-level modules would escape it (none does).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display())) {
            let p = entry.expect("a folder entry").path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The code of a file without its `//` comments (doc comments included) and without its unit
/// tests (from the first `#[cfg(test)]` on, where this crate keeps them): a test may use a
/// sibling's helpers without making the modules depend on each other.
fn code_of(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .take_while(|l| l.trim() != "#[cfg(test)]")
        .map(|l| match l.find("//") {
            // A `//` inside a string literal ("http://") is rare in paths we look for; cutting
            // there only hides text, it never invents a dependency.
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The first path segment after `prefix`, at each place `prefix` stands in `code`, and each first
/// segment of a brace group `prefix{a, b::c}`.
fn names_after(code: &str, prefix: &str) -> BTreeSet<String> {
    let ident = |s: &str| -> String {
        s.trim()
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut names = BTreeSet::new();
    for (i, _) in code.match_indices(prefix) {
        // `super::` must not be the tail of a longer `super::super::`.
        if code[..i].ends_with("::") {
            continue;
        }
        let rest = &code[i + prefix.len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            names.extend(group[..end].split(',').map(ident));
        } else {
            names.insert(ident(rest));
        }
    }
    names.retain(|n| !n.is_empty() && n != "self" && n != "super");
    names
}

/// The child modules of `src/<root>` (a folder such as `engine` or `engine/render/gpu`) that each
/// of its child modules names, as `crate::<root>::X` or through as many `super::` as lead from
/// its file to the root.
fn imports(root: &str) -> BTreeMap<String, BTreeSet<String>> {
    let base = src().join(root);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in rust_files(&base) {
        let rel = file.strip_prefix(&base).expect("under its root");
        let parts: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        let module = parts[0].trim_end_matches(".rs").to_string();
        if module == "mod" {
            continue;
        }
        let depth = parts.len() - usize::from(parts.last().is_some_and(|f| f == "mod.rs"));
        let code = code_of(&file);
        let mut names = names_after(&code, &format!("crate::{}::", root.replace('/', "::")));
        names.extend(names_after(&code, &"super::".repeat(depth)));
        names.remove(&module);
        graph.entry(module).or_default().extend(names);
    }
    // Names of items of the root module itself (`super::Shared`) are not modules: drop them.
    let modules: BTreeSet<String> = graph.keys().cloned().collect();
    for names in graph.values_mut() {
        names.retain(|n| modules.contains(n));
    }
    graph
}

/// The layer of each engine module: a module may name only modules of a lower layer.
const ENGINE_LAYERS: &[&[&str]] = &[
    &["stroke", "bernstein"],
    &["splat"],
    &["optim"],
    &["render"],
    &["input", "export", "metrics", "init"],
    &["fit"],
    &["pipeline"],
    &["clip"],
];

fn layer_of(module: &str) -> Option<usize> {
    ENGINE_LAYERS.iter().position(|l| l.contains(&module))
}

#[test]
fn every_engine_module_has_a_layer() {
    for module in imports("engine").keys() {
        assert!(
            layer_of(module).is_some(),
            "src/engine/{module} is in no layer of tests/core/layers.rs: give it one"
        );
    }
}

#[test]
fn engine_modules_name_only_lower_layers_and_neither_service_nor_cli() {
    let mut wrong = Vec::new();
    for (module, names) in imports("engine") {
        let Some(own) = layer_of(&module) else {
            continue;
        };
        for name in names {
            match layer_of(&name) {
                // Within a layer only the modules listed together (input, export, metrics, init)
                // may name each other; the cycle test below keeps them acyclic.
                Some(l) if l < own || (l == own && ENGINE_LAYERS[l].len() > 1) => {}
                _ => wrong.push(format!("engine::{module} names engine::{name}")),
            }
        }
    }
    for file in rust_files(&src().join("engine")) {
        let code = code_of(&file);
        for bad in ["crate::service", "crate::cli"] {
            if code.contains(bad) {
                wrong.push(format!("{} names {bad}", file.display()));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports pointing up:\n{}",
        wrong.join("\n")
    );
}

/// The first cycle of `graph`, if any, as a path of module names.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(node) {
            Some(2) => return None,
            Some(1) => {
                let start = path.iter().position(|n| n == node).unwrap_or(0);
                let mut cycle = path[start..].to_vec();
                cycle.push(node.to_string());
                return Some(cycle);
            }
            _ => {}
        }
        state.insert(node.to_string(), 1);
        path.push(node.to_string());
        for next in graph.get(node).into_iter().flatten() {
            if let Some(c) = visit(next, graph, state, path) {
                return Some(c);
            }
        }
        path.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in graph.keys() {
        if let Some(c) = visit(node, graph, &mut state, &mut Vec::new()) {
            return Some(c);
        }
    }
    None
}

#[test]
fn no_two_engine_modules_import_each_other_in_a_cycle() {
    let graph = imports("engine");
    assert_eq!(find_cycle(&graph), None, "engine modules in a cycle");
}

#[test]
fn no_two_service_modules_import_each_other_in_a_cycle() {
    let graph = imports("service");
    assert!(graph.len() > 5, "service modules found: {:?}", graph.keys());
    assert_eq!(find_cycle(&graph), None, "service modules in a cycle");
}

#[test]
fn no_two_modules_of_a_subsystem_import_each_other_in_a_cycle() {
    for root in [
        "engine/render",
        "engine/render/gpu",
        "engine/splat",
        "engine/init",
        "engine/fit",
        "engine/export",
        "service/store",
        "service/http",
    ] {
        let graph = imports(root);
        assert!(graph.len() > 1, "{root}: modules found: {:?}", graph.keys());
        assert_eq!(find_cycle(&graph), None, "modules of {root} in a cycle");
    }
}

#[test]
fn the_cycle_finder_sees_a_cycle() {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    g.entry("a".into()).or_default().insert("b".into());
    g.entry("b".into()).or_default().insert("c".into());
    g.entry("c".into()).or_default().insert("a".into());
    assert_eq!(
        find_cycle(&g),
        Some(vec!["a".into(), "b".into(), "c".into(), "a".into()])
    );
    g.get_mut("c").expect("c").clear();
    assert_eq!(find_cycle(&g), None);
}
