//! The module graph of a crate's `src` tree, for the invariant "no import cycle inside a crate"
//! (ARCHITECTURE.md; checked by `tests/tests/module_graph.rs` for every crate of the workspace).
//!
//! A node is a module: a module file (`a/b.rs`, `a/b/mod.rs`, the crate root `lib.rs`/`main.rs`) or
//! an inline `mod name { .. }` (unit-test modules are nodes of their own: nothing imports them, so
//! their edges cannot close a cycle, but they do count at the top-level-folder level). An edge
//! `A -> B` is a path written in `A`'s code (a `use` tree, fully expanded, or a path in an
//! expression or type) that names `B` or an item of `B`: `crate::..`, `super::..`, `self::..`, or a
//! path that starts with the name of one of `A`'s child modules. The path is resolved to the
//! deepest module it names, so `crate::geom::mesh::Mesh` is an edge to `geom::mesh`, not to `geom`.
//! Declaring a child (`mod b;`) is not an edge. Comments (doc comments and their intra-doc links
//! included) and string literals are skipped: they are not dependencies of the code.
//!
//! Not seen: methods called on values (no path is written) and macro-generated paths. This is a
//! check of what the source says, not of what rustc resolves.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Where an edge was seen first: file, line and the path as written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EdgeSite {
    pub file: PathBuf,
    pub line: usize,
    pub path: String,
}

/// Modules (`crate`, `crate::geom`, `crate::geom::mesh`, ..) and the edges between them.
#[derive(Debug, Clone, Default)]
pub struct ModuleGraph {
    pub modules: BTreeSet<String>,
    pub edges: BTreeMap<String, BTreeMap<String, EdgeSite>>,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Ident(String),
    PathSep,
    Open,
    Close,
    Comma,
    Semi,
    Star,
    Dollar,
    Other(char),
}

/// Tokens of Rust source with comments, strings and char literals removed, each with its line.
fn tokens(src: &str) -> Vec<(Tok, usize)> {
    let c: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let (mut i, mut line) = (0usize, 1usize);
    let at = |k: usize| c.get(k).copied().unwrap_or('\0');
    while i < c.len() {
        let ch = c[i];
        if ch == '\n' {
            line += 1;
            i += 1;
        } else if ch.is_whitespace() {
            i += 1;
        } else if ch == '/' && at(i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if ch == '/' && at(i + 1) == '*' {
            let mut depth = 0usize;
            while i < c.len() {
                if c[i] == '/' && at(i + 1) == '*' {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if c[i] == '\n' {
                        line += 1;
                    }
                    i += 1;
                }
            }
        } else if ch == '"' {
            i += 1;
            while i < c.len() && c[i] != '"' {
                if c[i] == '\\' {
                    i += 1;
                }
                if at(i) == '\n' {
                    line += 1;
                }
                i += 1;
            }
            i += 1;
        } else if ch == '\'' {
            if at(i + 1) == '\\' {
                // Escaped char literal.
                i += 2;
                while i < c.len() && c[i] != '\'' {
                    i += 1;
                }
                i += 1;
            } else if at(i + 2) == '\'' {
                i += 3;
            } else {
                // A lifetime: the name that follows is not a path.
                i += 1;
                while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                    i += 1;
                }
            }
        } else if ch.is_alphabetic() || ch == '_' {
            let start = i;
            while i < c.len() && (c[i].is_alphanumeric() || c[i] == '_') {
                i += 1;
            }
            let word: String = c[start..i].iter().collect();
            let raw_string = (word == "r" || word == "br")
                && (at(i) == '"' || (at(i) == '#' && (at(i + 1) == '"' || at(i + 1) == '#')));
            if raw_string {
                let mut hashes = 0usize;
                while at(i) == '#' {
                    hashes += 1;
                    i += 1;
                }
                i += 1;
                loop {
                    if i >= c.len() {
                        break;
                    }
                    if c[i] == '"' && (1..=hashes).all(|h| at(i + h) == '#') {
                        i += 1 + hashes;
                        break;
                    }
                    if c[i] == '\n' {
                        line += 1;
                    }
                    i += 1;
                }
            } else if word == "b" && at(i) == '"' {
                // Byte string: the quote is handled on the next turn.
            } else {
                out.push((Tok::Ident(word), line));
            }
        } else if ch.is_ascii_digit() {
            while i < c.len()
                && (c[i].is_alphanumeric() || c[i] == '_' || c[i] == '.')
                && !(c[i] == '.' && at(i + 1) == '.')
            {
                i += 1;
            }
        } else {
            let t = match ch {
                ':' if at(i + 1) == ':' => {
                    i += 1;
                    Tok::PathSep
                }
                '{' => Tok::Open,
                '}' => Tok::Close,
                ',' => Tok::Comma,
                ';' => Tok::Semi,
                '*' => Tok::Star,
                '$' => Tok::Dollar,
                other => Tok::Other(other),
            };
            out.push((t, line));
            i += 1;
        }
    }
    out
}

/// The module path of a source file relative to `src` (`crate`, `crate::a`, `crate::a::b`).
fn module_of_file(rel: &Path) -> String {
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    let Some(last) = parts.pop() else { return "crate".to_owned() };
    let stem = last.trim_end_matches(".rs").to_owned();
    if !(parts.is_empty() && (stem == "lib" || stem == "main")) && stem != "mod" {
        parts.push(stem);
    }
    std::iter::once("crate".to_owned()).chain(parts).collect::<Vec<_>>().join("::")
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    let mut entries: Vec<_> = std::fs::read_dir(dir)?.collect::<Result<_, _>>()?;
    entries.sort_by_key(std::fs::DirEntry::path);
    for e in entries {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out)?;
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
    Ok(())
}

/// Expands a `use` tree starting at `toks[*i]` into full paths (segments), advancing `*i` past it.
fn use_tree(toks: &[(Tok, usize)], i: &mut usize, prefix: &[String], out: &mut Vec<Vec<String>>) {
    let mut path = prefix.to_vec();
    loop {
        match toks.get(*i).map(|t| &t.0) {
            Some(Tok::Ident(w)) if w == "as" => {
                *i += 2;
                out.push(path);
                return;
            }
            Some(Tok::Ident(w)) => {
                path.push(w.clone());
                *i += 1;
            }
            Some(Tok::PathSep) => *i += 1,
            Some(Tok::Star) => {
                *i += 1;
                out.push(path);
                return;
            }
            Some(Tok::Open) => {
                *i += 1;
                loop {
                    match toks.get(*i).map(|t| &t.0) {
                        Some(Tok::Close) => {
                            *i += 1;
                            return;
                        }
                        Some(Tok::Comma) => *i += 1,
                        None => return,
                        _ => use_tree(toks, i, &path, out),
                    }
                }
            }
            _ => {
                if path.len() > prefix.len() {
                    out.push(path);
                }
                return;
            }
        }
    }
}

/// A path written in a module: the module (file or inline), the path's segments, its line.
type WrittenPath = (String, Vec<String>, usize);

/// Paths written in a file's code, and the inline modules it declares.
fn paths_in(file_module: &str, src: &str) -> (Vec<WrittenPath>, Vec<String>) {
    let toks = tokens(src);
    let mut found = Vec::new();
    let mut inline_modules = Vec::new();
    // (module, brace depth at which it closes)
    let mut stack: Vec<(String, usize)> = vec![(file_module.to_owned(), usize::MAX)];
    let mut depth = 0usize;
    let mut i = 0usize;
    while i < toks.len() {
        let current = stack.last().map_or_else(|| file_module.to_owned(), |s| s.0.clone());
        match &toks[i].0 {
            Tok::Open => {
                depth += 1;
                i += 1;
            }
            Tok::Close => {
                depth = depth.saturating_sub(1);
                if stack.len() > 1 && stack.last().is_some_and(|s| s.1 == depth) {
                    stack.pop();
                }
                i += 1;
            }
            Tok::Ident(w) if w == "mod" => {
                if let (Some((Tok::Ident(name), _)), Some((Tok::Open, _))) = (toks.get(i + 1), toks.get(i + 2)) {
                    let m = format!("{current}::{name}");
                    inline_modules.push(m.clone());
                    stack.push((m, depth));
                    depth += 1;
                    i += 3;
                } else {
                    i += 2;
                }
            }
            Tok::Ident(w) if w == "use" => {
                let line = toks[i].1;
                i += 1;
                let mut paths = Vec::new();
                use_tree(&toks, &mut i, &[], &mut paths);
                found.extend(paths.into_iter().map(|p| (current.clone(), p, line)));
            }
            Tok::Ident(w) => {
                let after_dollar = i > 0 && toks[i - 1].0 == Tok::Dollar;
                let after_sep = i > 0 && toks[i - 1].0 == Tok::PathSep;
                let visibility_in =
                    i >= 3 && toks[i - 1].0 == Tok::Ident("in".to_owned()) && toks[i - 2].0 == Tok::Other('(');
                let line = toks[i].1;
                let mut path = vec![w.clone()];
                i += 1;
                while let (Some((Tok::PathSep, _)), Some((Tok::Ident(next), _))) = (toks.get(i), toks.get(i + 1)) {
                    path.push(next.clone());
                    i += 2;
                }
                if path.len() > 1 && !after_dollar && !after_sep && !visibility_in {
                    found.push((current, path, line));
                }
            }
            _ => i += 1,
        }
    }
    (found, inline_modules)
}

/// The deepest known module that `path`, written in module `from`, names (`None`: outside the crate).
fn resolve(from: &str, path: &[String], modules: &BTreeSet<String>) -> Option<String> {
    let mut abs: Vec<String> = from.split("::").map(str::to_owned).collect();
    let mut rest = path;
    match path.first().map(String::as_str) {
        Some("crate") => {
            abs = vec!["crate".to_owned()];
            rest = &path[1..];
        }
        Some("self") => rest = &path[1..],
        Some("super") => {
            while rest.first().is_some_and(|s| s == "super") {
                abs.pop();
                rest = &rest[1..];
            }
            if abs.is_empty() {
                return None;
            }
        }
        Some(first) => {
            if !modules.contains(&format!("{from}::{first}")) {
                return None;
            }
        }
        None => return None,
    }
    let mut best = abs.join("::");
    for seg in rest {
        abs.push(seg.clone());
        let m = abs.join("::");
        if modules.contains(&m) {
            best = m;
        } else {
            break;
        }
    }
    Some(best)
}

/// Reads every `.rs` file under `src` (a crate's `src` folder) and builds its module graph.
///
/// # Errors
/// When a file cannot be read.
pub fn crate_module_graph(src: &Path) -> std::io::Result<ModuleGraph> {
    let mut files = Vec::new();
    rust_files(src, &mut files)?;
    // `main.rs` next to `lib.rs` is a second crate (the binary): its modules are under `crate`
    // too, which is right as long as the binary's modules and the library's have different names.
    let mut sources = Vec::new();
    let mut graph = ModuleGraph::default();
    for f in &files {
        let rel = f.strip_prefix(src).unwrap_or(f);
        let module = module_of_file(rel);
        let text = std::fs::read_to_string(f)?;
        let (paths, inline) = paths_in(&module, &text);
        graph.modules.insert(module);
        graph.modules.extend(inline);
        sources.push((f.clone(), paths));
    }
    for (file, paths) in sources {
        for (from, path, line) in paths {
            let Some(to) = resolve(&from, &path, &graph.modules) else { continue };
            if to != from {
                graph.edges.entry(from).or_default().entry(to).or_insert_with(|| EdgeSite {
                    file: file.clone(),
                    line,
                    path: path.join("::"),
                });
            }
        }
    }
    Ok(graph)
}

impl ModuleGraph {
    /// The same graph with every module replaced by its top-level module (`crate::geom::mesh`
    /// -> `crate::geom`; the crate root stays `crate`), edges inside one top-level module dropped.
    pub fn top_level(&self) -> ModuleGraph {
        let top = |m: &str| m.split("::").take(2).collect::<Vec<_>>().join("::");
        let mut g = ModuleGraph { modules: self.modules.iter().map(|m| top(m)).collect(), ..Default::default() };
        for (from, tos) in &self.edges {
            for (to, site) in tos {
                let (a, b) = (top(from), top(to));
                if a != b {
                    g.edges.entry(a).or_default().entry(b).or_insert_with(|| site.clone());
                }
            }
        }
        g
    }

    /// A cycle `[a, b, .., a]` when there is one.
    pub fn find_cycle(&self) -> Option<Vec<String>> {
        #[derive(Clone, Copy, PartialEq)]
        enum Mark {
            New,
            Open,
            Done,
        }
        fn visit(
            g: &ModuleGraph,
            m: &str,
            marks: &mut BTreeMap<String, Mark>,
            stack: &mut Vec<String>,
        ) -> Option<Vec<String>> {
            marks.insert(m.to_owned(), Mark::Open);
            stack.push(m.to_owned());
            for to in g.edges.get(m).into_iter().flat_map(BTreeMap::keys) {
                match marks.get(to).copied().unwrap_or(Mark::New) {
                    Mark::Open => {
                        let start = stack.iter().position(|s| s == to).unwrap_or(0);
                        let mut cycle = stack[start..].to_vec();
                        cycle.push(to.clone());
                        return Some(cycle);
                    }
                    Mark::New => {
                        if let Some(c) = visit(g, to, marks, stack) {
                            return Some(c);
                        }
                    }
                    Mark::Done => {}
                }
            }
            stack.pop();
            marks.insert(m.to_owned(), Mark::Done);
            None
        }
        let mut marks = BTreeMap::new();
        for m in &self.modules {
            if marks.get(m).copied().unwrap_or(Mark::New) == Mark::New {
                if let Some(c) = visit(self, m, &mut marks, &mut Vec::new()) {
                    return Some(c);
                }
            }
        }
        None
    }

    /// Every group of modules that lie on a common cycle (strongly connected components of more
    /// than one module), each sorted.
    pub fn cyclic_groups(&self) -> Vec<Vec<String>> {
        struct Tarjan<'g> {
            g: &'g ModuleGraph,
            index: BTreeMap<String, usize>,
            low: BTreeMap<String, usize>,
            stack: Vec<String>,
            on_stack: BTreeSet<String>,
            groups: Vec<Vec<String>>,
        }
        impl Tarjan<'_> {
            fn visit(&mut self, m: &str) {
                let i = self.index.len();
                self.index.insert(m.to_owned(), i);
                self.low.insert(m.to_owned(), i);
                self.stack.push(m.to_owned());
                self.on_stack.insert(m.to_owned());
                let tos: Vec<String> = self.g.edges.get(m).into_iter().flat_map(BTreeMap::keys).cloned().collect();
                for to in tos {
                    if !self.index.contains_key(&to) {
                        self.visit(&to);
                        let l = self.low[&to].min(self.low[m]);
                        self.low.insert(m.to_owned(), l);
                    } else if self.on_stack.contains(&to) {
                        let l = self.index[&to].min(self.low[m]);
                        self.low.insert(m.to_owned(), l);
                    }
                }
                if self.low[m] == self.index[m] {
                    let mut group = Vec::new();
                    while let Some(top) = self.stack.pop() {
                        self.on_stack.remove(&top);
                        let done = top == m;
                        group.push(top);
                        if done {
                            break;
                        }
                    }
                    if group.len() > 1 {
                        group.sort();
                        self.groups.push(group);
                    }
                }
            }
        }
        let mut t = Tarjan {
            g: self,
            index: BTreeMap::new(),
            low: BTreeMap::new(),
            stack: Vec::new(),
            on_stack: BTreeSet::new(),
            groups: Vec::new(),
        };
        for m in &self.modules {
            if !t.index.contains_key(m) {
                t.visit(m);
            }
        }
        t.groups.sort();
        t.groups
    }

    /// A cycle through the modules of `group` only (one of [`Self::cyclic_groups`]).
    pub fn find_cycle_in(&self, group: &[String]) -> Option<Vec<String>> {
        let keep: BTreeSet<&String> = group.iter().collect();
        let sub = ModuleGraph {
            modules: group.iter().cloned().collect(),
            edges: self
                .edges
                .iter()
                .filter(|(from, _)| keep.contains(from))
                .map(|(from, tos)| {
                    (
                        from.clone(),
                        tos.iter()
                            .filter(|(to, _)| keep.contains(to))
                            .map(|(to, site)| (to.clone(), site.clone()))
                            .collect(),
                    )
                })
                .collect(),
        };
        sub.find_cycle()
    }

    /// A cycle written out edge by edge, with where each edge was seen.
    pub fn describe(&self, cycle: &[String]) -> String {
        let mut s = String::new();
        for w in cycle.windows(2) {
            let site = self.edges.get(&w[0]).and_then(|t| t.get(&w[1]));
            let at = site.map_or_else(String::new, |e| format!("  ({}:{}: {})", e.file.display(), e.line, e.path));
            s.push_str(&format!("  {} -> {}{}\n", w[0], w[1], at));
        }
        s
    }
}

/// Checks that a crate's module graph has no cycle, at module level and between top-level
/// modules (folders). The error names the cycle edge by edge.
///
/// # Errors
/// A message with the cycle, or with the IO error.
pub fn check_acyclic(src: &Path) -> Result<ModuleGraph, String> {
    let g = crate_module_graph(src).map_err(|e| format!("{}: {e}", src.display()))?;
    let report = |what: &str, g: &ModuleGraph, c: &[String]| {
        let groups: Vec<String> = g.cyclic_groups().iter().map(|grp| format!("  {{{}}}", grp.join(", "))).collect();
        format!(
            "import cycle between {what} of {}:\n{}modules on cycles:\n{}",
            src.display(),
            g.describe(c),
            groups.join("\n")
        )
    };
    if let Some(c) = g.find_cycle() {
        return Err(report("modules", &g, &c));
    }
    let top = g.top_level();
    if let Some(c) = top.find_cycle() {
        return Err(report("top-level modules", &top, &c));
    }
    Ok(g)
}
