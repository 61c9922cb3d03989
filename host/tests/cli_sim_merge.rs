//! `omnidrive sim merge` run as the built binary, the way DisCoRL joins its three tasks:
//! two task datasets merged, then the merged folder merged with the third.
//! robotics-rl-srl's `dataset_merger.py` reads `env_globals.json` from each folder it
//! merges, so the merged folder must carry one (the first source's, as that merger copies
//! it) or the second merge fails there.

mod common;

use common::{omnidrive, text};

use std::path::Path;
use std::process::Output;



/// `N rows` out of the CLI's summary line (`… 1 episodes, 251 rows, …`).
fn rows_in(stdout: &str) -> usize {
    stdout
        .split(" rows")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no row count in {stdout:?}"))
}

/// Records one small episode of `task` into `dir`; returns its rows.
fn record(dir: &Path, task: &str, seed: &str) -> usize {
    let out = omnidrive(&[
        "sim",
        "dataset",
        "--task",
        task,
        "--episodes",
        "1",
        "--seed",
        seed,
        "--size",
        "32",
        "--short-episodes",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    rows_in(&text(&out.stdout))
}

fn merge(out: &Path, sources: &[&Path]) -> Output {
    let mut args = vec!["sim", "merge", "--out", out.to_str().unwrap()];
    args.extend(sources.iter().map(|s| s.to_str().unwrap()));
    omnidrive(&args)
}

/// The frames in a dataset's `record_*` folders, and how many such folders.
fn frames_and_records(dir: &Path) -> (usize, usize) {
    let mut frames = 0;
    let mut records = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir()
            && p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("record_")
        {
            records += 1;
            frames += std::fs::read_dir(&p)
                .unwrap()
                .filter(|f| {
                    f.as_ref()
                        .unwrap()
                        .path()
                        .extension()
                        .is_some_and(|x| x == "jpg")
                })
                .count();
        }
    }
    (frames, records)
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .unwrap()
}

#[test]
fn a_merged_dataset_merges_again_with_the_first_sources_env_globals() {
    let dir = common::tmpdir("cli-sim-merge");
    let (tr, tc, te) = (dir.join("tr"), dir.join("tc"), dir.join("te"));
    let n = [
        record(&tr, "TR", "0"),
        record(&tc, "TC", "1"),
        record(&te, "TE", "2"),
    ];
    assert!(n.iter().all(|&r| r > 0), "{n:?}");
    // the task flags differ per source: which one the merge keeps is visible
    assert_ne!(
        json(&tr.join("env_globals.json")),
        json(&te.join("env_globals.json"))
    );

    let trtc = dir.join("trtc");
    let out = merge(&trtc, &[&tr, &tc]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!(
        rows_in(&text(&out.stdout)),
        n[0] + n[1],
        "{}",
        text(&out.stdout)
    );
    assert_eq!(
        std::fs::read(trtc.join("env_globals.json")).expect("merge writes env_globals.json"),
        std::fs::read(tr.join("env_globals.json")).unwrap(),
        "the first source's env_globals.json, byte for byte"
    );

    // the merged folder as a source, as DisCoRL merges its third task
    let all = dir.join("all");
    let out = merge(&all, &[&trtc, &te]);
    assert!(
        out.status.success(),
        "merging a merged folder: {}",
        text(&out.stderr)
    );
    let total = n.iter().sum::<usize>();
    assert_eq!(rows_in(&text(&out.stdout)), total, "{}", text(&out.stdout));
    assert_eq!(frames_and_records(&all), (total, 3));
    let globals = json(&all.join("env_globals.json"));
    assert_eq!(globals, json(&tr.join("env_globals.json")));
    assert_eq!(globals["simple_continual_target"], true, "{globals}");
    assert_eq!(globals["RENDER_WIDTH"], 32, "{globals}");
    let conf = json(&all.join("dataset_config.json"));
    let from: Vec<u64> = conf["merged_from"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["rows"].as_u64().unwrap())
        .collect();
    assert_eq!(from, [(n[0] + n[1]) as u64, n[2] as u64], "{conf}");

    // a source without env_globals.json is refused before anything is written
    let bare = dir.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    let refused = dir.join("refused");
    let out = merge(&refused, &[&bare, &te]);
    common::assert_refused(&out, "no env_globals.json");
    assert!(!refused.exists());
}
