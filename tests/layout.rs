//! The layout a maintainer relies on, checked: the README's command table names every
//! subcommand, every relative link of the README and `docs/` resolves (files and heading
//! anchors), gridcore's modules import each other in one direction only, and no source file
//! outside the tests grows past what a reader can hold.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The subcommands `semgrid [bench] --help` lists.
fn subcommands(args: &[&str]) -> Vec<String> {
    let out = Command::new(env!("CARGO_BIN_EXE_semgrid"))
        .args(args)
        .arg("--help")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let mut names = Vec::new();
    let mut listing = false;
    for line in text.lines() {
        if line.starts_with("Commands:") {
            listing = true;
            continue;
        }
        if listing {
            match line.strip_prefix("  ") {
                Some(rest) if !rest.starts_with(' ') => {
                    let name = rest.split_whitespace().next().unwrap_or("");
                    if name != "help" {
                        names.push(name.to_string());
                    }
                }
                Some(_) => {}
                None => break,
            }
        }
    }
    assert!(
        !names.is_empty(),
        "no subcommands in {args:?} --help:\n{text}"
    );
    names
}

#[test]
fn the_readme_command_table_names_every_subcommand() {
    let readme = read(&root().join("README.md"));
    let table: Vec<&str> = readme
        .lines()
        .skip_while(|l| !l.starts_with("## Commands"))
        .take_while(|l| !l.starts_with("## ") || l.starts_with("## Commands"))
        .filter(|l| l.starts_with("| `semgrid "))
        .collect();
    for name in subcommands(&[]) {
        if name == "bench" {
            continue;
        }
        assert!(
            table
                .iter()
                .any(|l| l.starts_with(&format!("| `semgrid {name}"))),
            "README.md's command table lacks `semgrid {name}`"
        );
    }
    let bench = table
        .iter()
        .find(|l| l.starts_with("| `semgrid bench "))
        .expect("README.md's command table lacks `semgrid bench`");
    let listed = bench
        .trim_start_matches("| `semgrid bench ")
        .split('`')
        .next()
        .unwrap()
        .replace('\\', "");
    let listed: BTreeSet<&str> = listed.split('|').collect();
    for name in subcommands(&["bench"]) {
        assert!(
            listed.contains(name.as_str()),
            "README.md's command table lacks `semgrid bench {name}` (lists {listed:?})"
        );
    }
}

/// GitHub's anchor of a Markdown heading: lower case, spaces to `-`, punctuation dropped.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The anchors of a Markdown file's headings (outside code blocks).
fn anchors(text: &str) -> BTreeSet<String> {
    let mut fenced = false;
    let mut out = BTreeSet::new();
    for line in text.lines() {
        if line.starts_with("```") {
            fenced = !fenced;
        } else if !fenced && line.starts_with('#') {
            out.insert(slug(line.trim_start_matches('#')));
        }
    }
    out
}

/// The targets of the inline links `[text](target)` of a Markdown file, outside code.
fn links(text: &str) -> Vec<String> {
    let mut fenced = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            let Some(end) = after.find(')') else { break };
            out.push(after[..end].to_string());
            rest = &after[end..];
        }
    }
    out
}

#[test]
fn every_relative_link_of_the_readme_and_the_docs_resolves() {
    let mut files = vec![root().join("README.md"), root().join("models/README.md")];
    for e in std::fs::read_dir(root().join("docs")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            files.push(p);
        }
    }
    let mut broken = Vec::new();
    let mut checked = 0;
    for file in &files {
        let text = read(file);
        for link in links(&text) {
            if link.contains("://") || link.starts_with("mailto:") {
                continue;
            }
            checked += 1;
            let (path, anchor) = match link.split_once('#') {
                Some((p, a)) => (p, Some(a)),
                None => (link.as_str(), None),
            };
            let target = if path.is_empty() {
                file.clone()
            } else {
                file.parent().unwrap().join(path)
            };
            if !target.exists() {
                broken.push(format!("{}: {link}: no such file", file.display()));
                continue;
            }
            if let Some(a) = anchor {
                if !anchors(&read(&target)).contains(a) {
                    broken.push(format!("{}: {link}: no such heading", file.display()));
                }
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
    assert!(checked > 20, "only {checked} relative links found");
}

/// The top-level module of gridcore that `path` (under `gridcore/src`) belongs to.
fn module_of(path: &Path) -> String {
    let rel = path
        .strip_prefix(root().join("gridcore/src"))
        .unwrap()
        .to_string_lossy()
        .into_owned();
    rel.split('/')
        .next()
        .unwrap()
        .trim_end_matches(".rs")
        .to_string()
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

#[test]
fn gridcore_modules_import_each_other_in_one_direction() {
    // The documented order: a module may use only modules before it.
    let order = [
        "isa",
        "error",
        "geometry",
        "points",
        "layers",
        "labels",
        "sparse",
        "exact",
        "polar",
        "mapper",
        "parallel",
        "encode",
        "confusion",
        "boxed",
        "owned",
        "lib",
    ];
    let rank: BTreeMap<&str, usize> = order.iter().enumerate().map(|(i, m)| (*m, i)).collect();
    let mut files = Vec::new();
    rust_files(&root().join("gridcore/src"), &mut files);
    let mut wrong = Vec::new();
    for f in &files {
        let from = module_of(f);
        let Some(&r) = rank.get(from.as_str()) else {
            wrong.push(format!(
                "{}: module {from} is not in the order",
                f.display()
            ));
            continue;
        };
        let text = read(f);
        // Test code may reach anywhere; the order is the library's.
        let code = text.split("#[cfg(test)]").next().unwrap();
        if f.file_name().is_some_and(|n| n == "tests.rs") {
            continue;
        }
        for (i, _) in code.match_indices("crate::") {
            let line_start = code[..i].rfind('\n').map_or(0, |n| n + 1);
            if code[line_start..].trim_start().starts_with("//") {
                continue; // a doc link, not an import
            }
            let rest = &code[i + 7..];
            // `crate::a::..` or `crate::{a::.., B}`: the first segment of each path.
            let names: Vec<String> = match rest.strip_prefix('{') {
                Some(list) => list[..list.find('}').unwrap_or(list.len())]
                    .split(',')
                    .map(|p| p.trim().split("::").next().unwrap_or("").to_string())
                    .collect(),
                None => vec![rest
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect()],
            };
            for to in names.into_iter().filter(|n| !n.is_empty()) {
                match rank.get(to.as_str()) {
                    Some(&t) if t < r || to == from => {}
                    // `crate::Error` and the other re-exports of lib.rs name no module.
                    None if to.chars().next().is_some_and(|c| c.is_uppercase()) => {}
                    _ => wrong.push(format!("{}: {from} uses crate::{to}", f.display())),
                }
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn no_source_file_outside_the_tests_is_longer_than_800_lines() {
    let mut files = Vec::new();
    for dir in ["src", "gridcore/src", "gridffi/src", "gridinfer/src"] {
        rust_files(&root().join(dir), &mut files);
    }
    let long: Vec<String> = files
        .iter()
        .filter(|f| f.file_name().is_some_and(|n| n != "tests.rs"))
        .filter_map(|f| {
            let n = read(f).lines().count();
            (n > 800).then(|| format!("{}: {n} lines", f.display()))
        })
        .collect();
    assert!(long.is_empty(), "{}", long.join("\n"));
    let main = read(&root().join("src/main.rs")).lines().count();
    assert!(
        main < 100,
        "src/main.rs: {main} lines (the Cli and its dispatch only)"
    );
    let readme = read(&root().join("README.md")).lines().count();
    assert!(
        readme <= 300,
        "README.md: {readme} lines (reference goes to docs/)"
    );
}
