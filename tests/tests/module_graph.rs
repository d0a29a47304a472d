//! The invariant "no import cycle inside a crate" (ARCHITECTURE.md): the module graph of every
//! crate's `src` tree is acyclic, module by module and between top-level modules (folders). See
//! `zeroscene_tests::module_graph` for what counts as an edge.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::path::Path;
use zeroscene_tests::module_graph::{check_acyclic, crate_module_graph};
use zeroscene_tests::workspace_root;

fn assert_acyclic(crate_src: &str) {
    let src = workspace_root().join(crate_src);
    let graph = match check_acyclic(&src) {
        Ok(g) => g,
        Err(e) => panic!("{e}"),
    };
    // The check must have seen the crate: modules and edges between them.
    assert!(graph.modules.len() > 3, "{crate_src}: only {} modules found", graph.modules.len());
    assert!(!graph.edges.is_empty(), "{crate_src}: no edges found");
}

#[test]
fn core_modules_have_no_cycle() {
    assert_acyclic("shared/core/src");
}

#[test]
fn gpu_modules_have_no_cycle() {
    assert_acyclic("shared/gpu/src");
}

#[test]
fn api_modules_have_no_cycle() {
    assert_acyclic("shared/api/src");
}

#[test]
fn xtask_modules_have_no_cycle() {
    assert_acyclic("xtask/src");
}

#[test]
fn backend_modules_have_no_cycle() {
    assert_acyclic("backend/src");
}

#[test]
fn frontend_modules_have_no_cycle() {
    assert_acyclic("frontend/src");
}

fn write(root: &Path, rel: &str, text: &str) {
    let p = root.join(rel);
    if let Some(dir) = p.parent() {
        std::fs::create_dir_all(dir).unwrap();
    }
    std::fs::write(p, text).unwrap();
}

/// The check can fail: planted cycles (through `use`, `super::` and an expression path; between
/// files and between folders only) are found and named; comments, strings and test modules
/// are not edges.
#[test]
fn planted_cycles_are_found() {
    let root = std::env::temp_dir().join(format!("zeroscene-module-graph-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    write(&root, "ok/src/lib.rs", "pub mod a;\npub mod b;\n");
    write(&root, "ok/src/a/mod.rs", "pub mod x;\npub mod y;\n");
    write(&root, "ok/src/a/x.rs", "// crate::b::z is only a comment\n/// [`crate::b::z::f`]\npub fn f() { let _ = \"crate::b::z\"; }\n#[cfg(test)]\nmod tests {\n    use super::*;\n    use crate::a::y::h;\n}\n");
    write(&root, "ok/src/a/y.rs", "use super::x::f;\npub(crate) fn h<'a>(s: &'a str) -> char { f(); 'x' }\n");
    write(&root, "ok/src/b/mod.rs", "pub mod z;\n");
    write(&root, "ok/src/b/z.rs", "use crate::a::{x::f, y};\npub fn g() { f(); }\n");
    let ok = check_acyclic(&root.join("ok/src")).unwrap();
    assert!(ok.edges["crate::b::z"].contains_key("crate::a::x"));
    assert!(ok.edges["crate::b::z"].contains_key("crate::a::y"));
    assert!(ok.edges["crate::a::y"].contains_key("crate::a::x"));
    assert!(!ok.edges.contains_key("crate::a::x"), "{:?}", ok.edges.get("crate::a::x"));
    // A unit-test module is a module of its own: a::x::tests -> a::y -> a::x is no cycle.
    assert!(ok.edges["crate::a::x::tests"].contains_key("crate::a::y"));

    // File level: a::x -> a::y (expression path) closes a::y -> a::x.
    write(&root, "cyc/src/lib.rs", "pub mod a;\n");
    write(&root, "cyc/src/a/mod.rs", "pub mod x;\npub mod y;\n");
    write(&root, "cyc/src/a/x.rs", "pub fn f() { super::y::h(); }\n");
    write(&root, "cyc/src/a/y.rs", "use crate::a::x::f;\npub fn h() { f(); }\n");
    let e = check_acyclic(&root.join("cyc/src")).unwrap_err();
    assert!(
        e.contains("between modules")
            && e.contains("crate::a::x -> crate::a::y")
            && e.contains("crate::a::y -> crate::a::x"),
        "{e}"
    );

    // Folder level only: a::x -> b::z and b::w -> a::y, no cycle between files.
    write(&root, "top/src/lib.rs", "pub mod a;\npub mod b;\n");
    write(&root, "top/src/a/mod.rs", "pub mod x;\npub mod y;\n");
    write(&root, "top/src/a/x.rs", "use crate::b::z::g;\n");
    write(&root, "top/src/a/y.rs", "pub fn h() {}\n");
    write(&root, "top/src/b/mod.rs", "pub mod w;\npub mod z;\n");
    write(&root, "top/src/b/z.rs", "pub fn g() {}\n");
    write(&root, "top/src/b/w.rs", "pub fn k() { crate::a::y::h(); }\n");
    assert!(crate_module_graph(&root.join("top/src")).unwrap().find_cycle().is_none());
    let e = check_acyclic(&root.join("top/src")).unwrap_err();
    assert!(
        e.contains("between top-level modules")
            && e.contains("crate::a -> crate::b")
            && e.contains("crate::b -> crate::a"),
        "{e}"
    );

    // A parent that re-exports its child while the child uses the parent.
    write(&root, "facade/src/lib.rs", "pub mod a;\n");
    write(&root, "facade/src/a/mod.rs", "mod x;\npub use x::f;\npub struct T;\n");
    write(&root, "facade/src/a/x.rs", "pub fn f(_: super::T) {}\n");
    let e = check_acyclic(&root.join("facade/src")).unwrap_err();
    assert!(e.contains("crate::a -> crate::a::x") && e.contains("crate::a::x -> crate::a"), "{e}");
    let _ = std::fs::remove_dir_all(&root);
}
