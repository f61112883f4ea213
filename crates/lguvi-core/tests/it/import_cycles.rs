//! No file-level import cycles inside any workspace crate (crates/README.md, "Shape rules").
//!
//! A file "imports" another when it names an item of the other's module: a `use` of a
//! `crate::` / `super::` / `self::` path or of a child module, or such a path written inline
//! (`crate::recording::is_mcap(..)`). Each path resolves to the deepest module that is a file of
//! its own (`src/a/b.rs` or `src/a/b/mod.rs`; inline modules belong to their file). Comments,
//! strings and `#[cfg(test)]` modules and `use`s are left out: tests may reach anywhere. The test
//! fails on any loop, two files or longer, and prints it with the line of each reference.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    PathSep,
    Open,
    Close,
    Semi,
    Comma,
    Star,
    Hash,
    LBracket,
    RBracket,
    LParen,
    RParen,
    Dollar,
    Dot,
    Other,
}

/// A module path inside one crate: `[]` is the crate root, `["synth", "teacher"]` its file.
type ModPath = Vec<String>;

/// Per crate: for each file's module, the modules it imports, with the first line and path
/// that does (for the message).
type Graph = BTreeMap<ModPath, BTreeMap<ModPath, (usize, String)>>;

// ---------------------------------------------------------------- tokens

fn is_ident_char(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Past the end of a string whose opening quote is just before `i`.
fn skip_string(c: &[char], mut i: usize) -> usize {
    while i < c.len() && c[i] != '"' {
        i += if c[i] == '\\' { 2 } else { 1 };
    }
    i + 1
}

/// Past a raw string whose `#`s (or quote) start at `i`.
fn skip_raw_string(c: &[char], mut i: usize) -> usize {
    let hashes = c[i..].iter().take_while(|&&x| x == '#').count();
    i += hashes + 1;
    while i < c.len() {
        if c[i] == '"'
            && c[i + 1..]
                .iter()
                .take(hashes)
                .filter(|&&x| x == '#')
                .count()
                == hashes
        {
            return i + 1 + hashes;
        }
        i += 1;
    }
    i
}

/// Past a char literal at `i` (the quote); a lifetime only loses its quote.
fn skip_quote(c: &[char], i: usize) -> usize {
    if c.get(i + 1) == Some(&'\\') {
        let close = c[i + 2..]
            .iter()
            .position(|&x| x == '\'')
            .map_or(c.len(), |p| p + i + 2);
        close + 1
    } else if c.get(i + 2) == Some(&'\'') {
        i + 3
    } else {
        i + 1
    }
}

fn skip_block_comment(c: &[char], mut i: usize) -> usize {
    let mut depth = 0;
    while i < c.len() {
        if c[i] == '/' && c.get(i + 1) == Some(&'*') {
            depth += 1;
            i += 2;
        } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
            depth -= 1;
            i += 2;
            if depth == 0 {
                return i;
            }
        } else {
            i += 1;
        }
    }
    i
}

/// A word at `i`: an identifier (raw ones too) or the prefix of a byte/raw string or byte char,
/// which is skipped. Returns the token, if any, and where to go on.
fn word(c: &[char], i: usize) -> (Option<Tok>, usize) {
    let j = i + c[i..].iter().take_while(|&&x| is_ident_char(x)).count();
    let w: String = c[i..j].iter().collect();
    let at = c.get(j).copied();
    let after = c.get(j + 1).copied();
    match (w.as_str(), at) {
        ("b" | "c", Some('"')) => (None, skip_string(c, j + 1)),
        ("b", Some('\'')) => (None, skip_quote(c, j)),
        ("r", Some('#')) if after.is_some_and(is_ident_char) => {
            let k = j + 1 + c[j + 1..].iter().take_while(|&&x| is_ident_char(x)).count();
            (Some(Tok::Ident(c[j + 1..k].iter().collect())), k)
        }
        ("r" | "br" | "cr", Some('"' | '#')) => (None, skip_raw_string(c, j)),
        _ if w.starts_with(|x: char| x.is_ascii_digit()) => (None, j),
        _ => (Some(Tok::Ident(w)), j),
    }
}

fn punct(ch: char) -> Tok {
    match ch {
        '{' => Tok::Open,
        '}' => Tok::Close,
        ';' => Tok::Semi,
        ',' => Tok::Comma,
        '*' => Tok::Star,
        '#' => Tok::Hash,
        '[' => Tok::LBracket,
        ']' => Tok::RBracket,
        '(' => Tok::LParen,
        ')' => Tok::RParen,
        '$' => Tok::Dollar,
        '.' => Tok::Dot,
        _ => Tok::Other,
    }
}

/// The tokens of a source file that matter here, each with its line; comments, strings and
/// char literals are dropped.
fn tokens(src: &str) -> Vec<(Tok, usize)> {
    let c: Vec<char> = src.chars().collect();
    let line_of = |i: usize| 1 + c[..i.min(c.len())].iter().filter(|&&x| x == '\n').count();
    let mut out = Vec::new();
    let mut i = 0;
    while i < c.len() {
        let (ch, next) = (c[i], c.get(i + 1).copied());
        let start = i;
        let tok = if ch.is_whitespace() {
            i += 1;
            None
        } else if ch == '/' && next == Some('/') {
            i += c[i..].iter().take_while(|&&x| x != '\n').count();
            None
        } else if ch == '/' && next == Some('*') {
            i = skip_block_comment(&c, i);
            None
        } else if ch == '"' {
            i = skip_string(&c, i + 1);
            None
        } else if ch == '\'' {
            i = skip_quote(&c, i);
            None
        } else if is_ident_char(ch) {
            let (t, j) = word(&c, i);
            i = j;
            t
        } else if ch == ':' && next == Some(':') {
            i += 2;
            Some(Tok::PathSep)
        } else {
            i += 1;
            Some(punct(ch))
        };
        if let Some(t) = tok {
            out.push((t, line_of(start)));
        }
    }
    out
}

// ---------------------------------------------------------------- paths in a file

fn ident(t: &[(Tok, usize)], i: usize) -> Option<&str> {
    match t.get(i) {
        Some((Tok::Ident(s), _)) => Some(s),
        _ => None,
    }
}

fn is(t: &[(Tok, usize)], i: usize, want: &Tok) -> bool {
    t.get(i).is_some_and(|(x, _)| x == want)
}

/// The paths of the use tree at `i`, each prefixed with `prefix`; returns where the tree ends.
fn use_tree(
    t: &[(Tok, usize)],
    mut i: usize,
    mut prefix: Vec<String>,
    out: &mut Vec<Vec<String>>,
) -> usize {
    if is(t, i, &Tok::PathSep) {
        prefix.push("::".into()); // `use ::name`: another crate
        i += 1;
    }
    loop {
        if let Some(s) = ident(t, i) {
            prefix.push(s.to_string());
            i += 1;
            if is(t, i, &Tok::PathSep) {
                i += 1;
                continue;
            }
            if ident(t, i) == Some("as") {
                i += 2;
            }
        } else if is(t, i, &Tok::Star) {
            i += 1;
        } else if is(t, i, &Tok::Open) {
            i += 1;
            while i < t.len() && !is(t, i, &Tok::Close) {
                i = use_tree(t, i, prefix.clone(), out);
                if is(t, i, &Tok::Comma) {
                    i += 1;
                }
            }
            return i + 1;
        }
        out.push(prefix);
        return i;
    }
}

/// Past the group that opens at `i` (`{`, `[` or `(`), nested groups included.
fn skip_group(t: &[(Tok, usize)], i: usize, open: &Tok, close: &Tok) -> usize {
    let mut depth = 0usize;
    for (k, (x, _)) in t.iter().enumerate().skip(i) {
        if x == open {
            depth += 1;
        } else if x == close {
            depth -= 1;
            if depth == 0 {
                return k + 1;
            }
        }
    }
    t.len()
}

/// The child modules a file declares (`mod x;`), and which of them are `#[cfg(test)]`.
fn declared_children(t: &[(Tok, usize)]) -> (BTreeSet<String>, BTreeSet<String>) {
    let (mut all, mut test) = (BTreeSet::new(), BTreeSet::new());
    let mut test_attr = false;
    let mut i = 0;
    while i < t.len() {
        if is(t, i, &Tok::Hash) && is(t, i + 1, &Tok::LBracket) {
            let end = skip_group(t, i + 1, &Tok::LBracket, &Tok::RBracket);
            test_attr |= is_cfg_test(&t[i + 2..end - 1]);
            i = end;
            continue;
        }
        if ident(t, i) == Some("mod")
            && let Some(name) = ident(t, i + 1)
            && is(t, i + 2, &Tok::Semi)
        {
            all.insert(name.to_string());
            if test_attr {
                test.insert(name.to_string());
            }
        }
        if matches!(t[i].0, Tok::Semi | Tok::Open | Tok::Close) {
            test_attr = false;
        }
        i += 1;
    }
    (all, test)
}

fn is_cfg_test(attr: &[(Tok, usize)]) -> bool {
    let kinds: Vec<&Tok> = attr.iter().map(|(x, _)| x).collect();
    kinds
        == [
            &Tok::Ident("cfg".into()),
            &Tok::LParen,
            &Tok::Ident("test".into()),
            &Tok::RParen,
        ]
}

/// Where a path written in module `scope` (of the file `file`, inline modules appended) points:
/// an absolute module path, or `None` for another crate.
fn absolute(
    path: &[String],
    scope: &[String],
    file: &[String],
    children: &BTreeSet<String>,
) -> Option<ModPath> {
    let first = path.first()?;
    let mut base: ModPath = scope.to_vec();
    let mut rest = path;
    match first.as_str() {
        "crate" => {
            base.clear();
            rest = &path[1..];
        }
        "self" => rest = &path[1..],
        "super" => {
            let supers = path.iter().take_while(|s| *s == "super").count();
            for _ in 0..supers {
                base.pop()?;
            }
            rest = &path[supers..];
        }
        name if scope == file && children.contains(name) => {}
        _ => return None,
    }
    base.extend(rest.iter().cloned());
    Some(base)
}

/// Every module path a file names outside its tests, with the line.
fn references(
    t: &[(Tok, usize)],
    file: &[String],
    children: &BTreeSet<String>,
) -> Vec<(ModPath, usize, String)> {
    let mut out = Vec::new();
    let mut scope: Vec<(String, usize)> = Vec::new(); // inline modules and the depth they opened at
    let (mut depth, mut test_attr, mut i) = (0usize, false, 0usize);
    while i < t.len() {
        let here: ModPath = file
            .iter()
            .cloned()
            .chain(scope.iter().map(|(n, _)| n.clone()))
            .collect();
        let prev = i.checked_sub(1).map(|p| &t[p].0);
        let mut push = |paths: Vec<Vec<String>>, line: usize| {
            for p in paths {
                if let Some(abs) = absolute(&p, &here, file, children) {
                    out.push((abs, line, p.join("::")));
                }
            }
        };
        match (&t[i].0, ident(t, i)) {
            (Tok::Hash, _) if is(t, i + 1, &Tok::LBracket) => {
                let end = skip_group(t, i + 1, &Tok::LBracket, &Tok::RBracket);
                test_attr |= is_cfg_test(&t[i + 2..end - 1]);
                i = end;
                continue;
            }
            (_, Some("mod")) if ident(t, i + 1).is_some() && is(t, i + 2, &Tok::Open) => {
                if test_attr {
                    i = skip_group(t, i + 2, &Tok::Open, &Tok::Close);
                    test_attr = false;
                    continue;
                }
                scope.push((ident(t, i + 1).unwrap_or_default().to_string(), depth));
                i += 2;
                continue;
            }
            (_, Some("use")) => {
                let mut paths = Vec::new();
                let end = use_tree(t, i + 1, Vec::new(), &mut paths);
                if !test_attr {
                    push(paths, t[i].1);
                }
                test_attr = false;
                i = end;
                continue;
            }
            (_, Some(s))
                if is(t, i + 1, &Tok::PathSep)
                    && !matches!(prev, Some(Tok::PathSep | Tok::Dollar | Tok::Dot))
                    && (matches!(s, "crate" | "self" | "super")
                        || (scope.is_empty() && children.contains(s))) =>
            {
                let mut p = vec![s.to_string()];
                let mut k = i + 2;
                while let Some(seg) = ident(t, k) {
                    p.push(seg.to_string());
                    if !is(t, k + 1, &Tok::PathSep) {
                        break;
                    }
                    k += 2;
                }
                push(vec![p], t[i].1);
                i = k;
            }
            (Tok::Open, _) => depth += 1,
            (Tok::Close, _) => {
                depth = depth.saturating_sub(1);
                if scope.last().is_some_and(|(_, d)| *d == depth) {
                    scope.pop();
                }
            }
            _ => {}
        }
        if matches!(t[i].0, Tok::Semi | Tok::Open | Tok::Close) {
            test_attr = false;
        }
        i += 1;
    }
    out
}

// ---------------------------------------------------------------- the graph of a crate

/// The module of a file under `src/`: `lib.rs`/`main.rs` are the root, `a/mod.rs` is `a`.
fn module_of(rel: &str) -> ModPath {
    let mut parts: Vec<String> = rel
        .trim_end_matches(".rs")
        .split('/')
        .map(String::from)
        .collect();
    let root = parts.len() == 1 && matches!(parts[0].as_str(), "lib" | "main");
    if root || parts.last().is_some_and(|l| l == "mod") {
        parts.pop();
    }
    parts
}

/// The import graph of one crate, given its `src/` files by relative path.
fn crate_graph(files: &BTreeMap<String, String>) -> Graph {
    let toks: BTreeMap<ModPath, Vec<(Tok, usize)>> = files
        .iter()
        .map(|(rel, src)| (module_of(rel), tokens(src)))
        .collect();
    let mut test_only: BTreeSet<ModPath> = BTreeSet::new();
    let mut children: BTreeMap<ModPath, BTreeSet<String>> = BTreeMap::new();
    for (m, t) in &toks {
        let (all, test) = declared_children(t);
        test_only.extend(
            test.iter()
                .map(|c| m.iter().cloned().chain([c.clone()]).collect()),
        );
        children.insert(m.clone(), all);
    }
    let live = |m: &ModPath| !test_only.iter().any(|t| m.starts_with(t));
    let mut graph = Graph::new();
    for (m, t) in toks.iter().filter(|(m, _)| live(m)) {
        let edges = graph.entry(m.clone()).or_default();
        for (abs, line, text) in references(t, m, &children[m]) {
            let target = (0..=abs.len())
                .rev()
                .map(|n| abs[..n].to_vec())
                .find(|p| toks.contains_key(p) && live(p));
            if let Some(target) = target.filter(|p| p != m) {
                edges.entry(target).or_insert((line, text));
            }
        }
    }
    graph
}

/// A loop in the graph, as its modules in order, if there is one.
fn find_cycle(graph: &Graph) -> Option<Vec<ModPath>> {
    fn visit(
        g: &Graph,
        m: &ModPath,
        path: &mut Vec<ModPath>,
        done: &mut BTreeSet<ModPath>,
    ) -> Option<Vec<ModPath>> {
        if let Some(at) = path.iter().position(|p| p == m) {
            return Some(path[at..].to_vec());
        }
        if done.contains(m) {
            return None;
        }
        path.push(m.clone());
        for next in g.get(m).into_iter().flat_map(BTreeMap::keys) {
            if let Some(c) = visit(g, next, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m.clone());
        None
    }
    let mut done = BTreeSet::new();
    graph
        .keys()
        .find_map(|m| visit(graph, m, &mut Vec::new(), &mut done))
}

/// Every loop, described: each found is broken at its closing import and the search goes on,
/// so one run of the test lists them all.
fn all_cycles(graph: &Graph) -> Vec<String> {
    let mut g = graph.clone();
    let mut out = Vec::new();
    while let Some(cycle) = find_cycle(&g) {
        out.push(describe(&g, &cycle));
        let (last, first) = (&cycle[cycle.len() - 1], &cycle[0]);
        g.get_mut(last).map(|e| e.remove(first));
    }
    out
}

fn describe(graph: &Graph, cycle: &[ModPath]) -> String {
    let name = |m: &ModPath| {
        if m.is_empty() {
            "(crate root)".to_string()
        } else {
            m.join("::")
        }
    };
    (0..cycle.len())
        .map(|k| {
            let (a, b) = (&cycle[k], &cycle[(k + 1) % cycle.len()]);
            let (line, text) = &graph[a][b];
            format!("  {} -> {} (line {line}: {text})", name(a), name(b))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn read_sources(dir: &Path, rel: &str, out: &mut BTreeMap<String, String>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        let name = p.file_name().unwrap().to_str().unwrap().to_string();
        let r = if rel.is_empty() {
            name.clone()
        } else {
            format!("{rel}/{name}")
        };
        if p.is_dir() {
            read_sources(&p, &r, out);
        } else if name.ends_with(".rs") {
            out.insert(r, std::fs::read_to_string(&p).unwrap());
        }
    }
}

// ---------------------------------------------------------------- tests

fn graph_of(files: &[(&str, &str)]) -> Graph {
    crate_graph(
        &files
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect(),
    )
}

fn m(path: &str) -> ModPath {
    path.split("::")
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect()
}

#[test]
fn no_workspace_crate_has_a_file_level_import_cycle() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut checked = BTreeMap::new();
    let mut dirs: Vec<_> = std::fs::read_dir(&crates)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    dirs.sort();
    for dir in dirs.into_iter().filter(|d| d.join("Cargo.toml").is_file()) {
        let mut files = BTreeMap::new();
        read_sources(&dir.join("src"), "", &mut files);
        let roots = ["lib.rs", "main.rs"]
            .iter()
            .filter(|r| files.contains_key(**r))
            .count();
        assert_eq!(
            roots,
            1,
            "{}: one crate root (lib.rs or main.rs) expected; teach this test the others",
            dir.display()
        );
        assert!(
            !files.keys().any(|f| f.starts_with("bin/")),
            "{}: src/bin is not modelled here",
            dir.display()
        );
        let name = dir.file_name().unwrap().to_str().unwrap().to_string();
        let graph = crate_graph(&files);
        let loops = all_cycles(&graph);
        assert!(
            loops.is_empty(),
            "{name}: files import each other in a loop (move what both need to a file of its own):\n{}",
            loops.join("\n\n")
        );
        checked.insert(name, (files.len(), graph));
    }
    // Not vacuous: every workspace crate was read, with imports, and known ones are seen.
    for c in ["lguvi-core", "raco-runtime", "raco-cli", "raco-py"] {
        let (files, g) = checked.get(c).unwrap_or_else(|| panic!("{c} not found"));
        let edges: usize = g.values().map(BTreeMap::len).sum();
        assert!(
            *files > 3 && edges > 3,
            "{c}: {files} files, {edges} imports"
        );
    }
    let core = &checked["lguvi-core"].1;
    assert!(core[&m("trajectories")].contains_key(&m("recording")));
    assert!(core[&m("recording")].contains_key(&m("trajectory_set")));
}

#[test]
fn a_loop_through_use_and_an_inline_path_is_found_with_its_lines() {
    let g = graph_of(&[
        ("lib.rs", "mod a;\nmod b;\nmod c;\n"),
        ("a.rs", "use crate::b::{B, self as bee};\npub struct A;\n"),
        ("b.rs", "pub struct B;\n\nfn f() -> usize { crate::c::N }\n"),
        ("c.rs", "pub const N: usize = super::a::A::SIZE;\n"),
    ]);
    let cycle = find_cycle(&g).expect("a -> b -> c -> a");
    assert_eq!(cycle.len(), 3, "{cycle:?}");
    let text = describe(&g, &cycle);
    assert!(text.contains("b -> c (line 3: crate::c::N)"), "{text}");
    assert!(
        text.contains("c -> a (line 1: super::a::A::SIZE)"),
        "{text}"
    );
}

#[test]
fn a_parent_and_its_child_file_are_a_loop_too() {
    let g = graph_of(&[
        ("lib.rs", "pub mod s;\n"),
        ("s/mod.rs", "mod x;\npub struct P;\npub fn g() { x::f() }\n"),
        ("s/x.rs", "use super::P;\npub fn f() {}\n"),
    ]);
    assert_eq!(find_cycle(&g), Some(vec![m("s"), m("s::x")]));
    // Each loop is listed, not only the first.
    let g = graph_of(&[
        ("lib.rs", "pub mod s;\nmod y;\nfn h() { y::f() }\n"),
        ("s/mod.rs", "mod x;\npub struct P;\npub fn g() { x::f() }\n"),
        ("s/x.rs", "use super::P;\npub fn f() {}\n"),
        ("y.rs", "pub fn f() -> usize { crate::h() }\n"),
    ]);
    assert_eq!(all_cycles(&g).len(), 2, "{:?}", all_cycles(&g));
}

#[test]
fn comments_strings_tests_and_other_crates_are_not_imports() {
    let g = graph_of(&[
        ("lib.rs", "mod a;\nmod b;\n#[cfg(test)]\nmod t;\n"),
        ("a.rs", "use crate::b::B;\npub struct A;\n"),
        (
            "b.rs",
            r####"//! [`crate::a::A`]
/* crate::a::A /* nested */ crate::a::A */
use std::collections::BTreeMap;
use ::serde::Deserialize;
pub struct B<'a>(&'a str);
const S: &str = "crate::a::A \" crate::a::A";
const R: &str = r#"crate::a::A "quoted" crate::a::A"#;
const Q: char = '"';
const E: char = '\'';
fn f(x: Self) -> u8 { x.crate_a(); b'"' }
macro_rules! m { () => { $crate::a::A } }
#[cfg(test)]
use crate::a::A;
#[cfg(test)]
mod tests {
    use super::*;
    use crate::a::A;
}
"####,
        ),
        ("t.rs", "use crate::a::A;\nuse crate::b::B;\n"),
    ]);
    assert_eq!(find_cycle(&g), None, "{g:?}");
    assert_eq!(g[&m("a")].keys().collect::<Vec<_>>(), [&m("b")]);
    assert!(g[&m("b")].is_empty(), "{g:?}");
    assert!(!g.contains_key(&m("t")), "a #[cfg(test)] file is left out");
}
