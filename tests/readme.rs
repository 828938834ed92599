//! The README's Rust code is excerpts of examples that compile: every ```` ```rust ```` block
//! names its example (`examples/NAME.rs`) in the paragraph before it, and each run of its lines
//! between `// …` marks is a run of lines of that example, in order (leading whitespace
//! aside). Built and linted with the examples, an excerpt cannot drift from code that works.

use std::path::Path;

const ELISION: &str = "// …";

/// Each ```` ```rust ```` block of `readme` with the example its paragraph names.
fn rust_blocks(readme: &str) -> Vec<(String, Vec<String>)> {
    let mut blocks = Vec::new();
    let mut named: Option<String> = None;
    let mut lines = readme.lines();
    while let Some(line) = lines.next() {
        if let Some(at) = line.find("examples/") {
            let rest = &line[at..];
            let end = rest.find(".rs").map(|e| e + 3);
            named = end.map(|e| rest[..e].to_owned());
        }
        if line.trim() == "```rust" {
            let body: Vec<String> =
                lines.by_ref().take_while(|l| l.trim() != "```").map(str::to_owned).collect();
            let example = named.take().unwrap_or_else(|| {
                panic!("a ```rust block that names no example: {:?}", body.first())
            });
            blocks.push((example, body));
        }
    }
    blocks
}

/// Whether `chunk` (trimmed lines) is a run of `file`'s lines at or after `from`; where it
/// ends.
fn find_run(file: &[&str], chunk: &[&str], from: usize) -> Option<usize> {
    (from..=file.len().checked_sub(chunk.len())?).find_map(|start| {
        let run = &file[start..start + chunk.len()];
        run.iter().zip(chunk).all(|(f, c)| f.trim() == c.trim()).then_some(start + chunk.len())
    })
}

#[test]
fn every_rust_block_of_the_readme_is_an_excerpt_of_a_compiled_example() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let blocks = rust_blocks(&readme);
    assert!(blocks.len() >= 2, "the README's embedding examples: {} blocks", blocks.len());
    for (example, body) in &blocks {
        let source = std::fs::read_to_string(root.join(example))
            .unwrap_or_else(|e| panic!("{example}, which the README quotes: {e}"));
        let file: Vec<&str> = source.lines().collect();
        let mut at = 0;
        for chunk in body.split(|l| l.trim() == ELISION) {
            let chunk: Vec<&str> = chunk.iter().map(String::as_str).collect();
            // (A blank line at an excerpt's edge is layout.)
            let first = chunk.iter().position(|l| !l.trim().is_empty()).unwrap_or(chunk.len());
            let last = chunk.iter().rposition(|l| !l.trim().is_empty()).map_or(first, |i| i + 1);
            let chunk = &chunk[first..last];
            if chunk.is_empty() {
                continue;
            }
            at = find_run(&file, chunk, at).unwrap_or_else(|| {
                panic!(
                    "README's excerpt of {example} is not in it (in order):\n{}",
                    chunk.join("\n")
                )
            });
        }
    }
}

#[test]
fn an_excerpt_that_is_not_in_its_example_is_found_out() {
    let file = ["fn main() {", "    let a = 1;", "    let b = 2;", "}"];
    assert_eq!(find_run(&file, &["let a = 1;", "let b = 2;"], 0), Some(3));
    assert_eq!(find_run(&file, &["let b = 2;", "let a = 1;"], 0), None, "out of order");
    assert_eq!(find_run(&file, &["let a = 1;"], 2), None, "before where the last run ended");
    let readme = "See [`examples/x.rs`](examples/x.rs):\n\n```rust\nlet a = 1;\n```\n";
    assert_eq!(
        rust_blocks(readme),
        vec![("examples/x.rs".to_owned(), vec!["let a = 1;".to_owned()])]
    );
}
