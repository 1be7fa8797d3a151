//! Records the git revision and the versions of the key dependencies for `manifest.json`.

use std::process::Command;

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .current_dir(&root)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let revision = match git(&["rev-parse", "HEAD"]) {
        Some(rev) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{rev}-dirty")
            } else {
                rev
            }
        }
        None => "unknown".to_string(),
    };
    println!("cargo:rustc-env=WQM_GIT_REVISION={revision}");
    let lock = std::fs::read_to_string(root.join("Cargo.lock")).unwrap_or_default();
    let wanted = [
        "clarabel",
        "rapier3d-f64",
        "tract-onnx",
        "nalgebra",
        "urdf-rs",
        "k",
    ];
    let mut found = Vec::new();
    let mut name = None;
    for line in lock.lines() {
        if let Some(n) = line.strip_prefix("name = ") {
            name = Some(n.trim_matches('"').to_string());
        } else if let Some(v) = line.strip_prefix("version = ") {
            if let Some(n) = name.take().filter(|n| wanted.contains(&n.as_str())) {
                found.push(format!("{n}={}", v.trim_matches('"')));
            }
        }
    }
    found.sort();
    found.dedup();
    // Several versions of one crate (k pulls older nalgebra and urdf-rs) are joined with '+'.
    let mut joined: Vec<String> = Vec::new();
    for kv in found {
        let (n, v) = kv.split_once('=').unwrap_or((&kv, ""));
        match joined
            .last_mut()
            .filter(|last| last.split_once('=').is_some_and(|(ln, _)| ln == n))
        {
            Some(last) => {
                last.push('+');
                last.push_str(v);
            }
            None => joined.push(kv.clone()),
        }
    }
    let found = joined;
    println!("cargo:rustc-env=WQM_CRATE_VERSIONS={}", found.join(";"));
    println!("cargo:rerun-if-changed=../Cargo.lock");
    println!("cargo:rerun-if-changed=../.git/HEAD");
    println!("cargo:rerun-if-changed=../.git/index");
}
