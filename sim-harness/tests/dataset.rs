//! Dataset writer and merger: layout, row counts, typed errors. Also leaves a small
//! dataset for the numpy check when `OMNIDRIVE_SIM_DATASET_OUT` is set.
use std::path::PathBuf;

use ndarray::{Array1, Array2};
use ndarray_npy::NpzReader;
use omnidrive_sim::dataset::{DatasetConfig, SamplingMode, merge_datasets, write_dataset};
use omnidrive_sim::randomize::Randomization;
use omnidrive_sim::{EscapeVariant, Look, RenderConfig, SimError, Task};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("omnidrive-ds-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small(dir: PathBuf, task: Task, mode: SamplingMode) -> DatasetConfig {
    DatasetConfig {
        mode,
        render: RenderConfig::new(64, 64),
        ..DatasetConfig::new(dir, task, 2, 5)
    }
}

#[test]
fn writes_robotics_rl_srl_layout_and_merges() {
    let look = Look::procedural();
    // Dataset names are folder names (they prefix images_path): write tr/, tc/, merged/
    // into one base folder, kept for the numpy check if OMNIDRIVE_SIM_DATASET_OUT is set.
    let keep = std::env::var("OMNIDRIVE_SIM_DATASET_OUT")
        .ok()
        .map(PathBuf::from);
    let base = keep.clone().unwrap_or_else(|| tmp("base"));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(&base).unwrap();
    let a = base.join("tr");
    let b = base.join("tc");
    let mut calls = 0u64;
    let sa = write_dataset(
        &small(a.clone(), Task::Reach, SamplingMode::OnPolicy),
        &look,
        &mut |_, _| calls += 1,
    )
    .unwrap();
    assert_eq!(sa.rows, 2 * 251);
    assert_eq!(calls, 2 * 251);
    assert!(a.join("record_000/frame000000.jpg").is_file());
    assert!(a.join("record_001/frame000250.jpg").is_file());
    assert!(!a.join("record_001/frame000251.jpg").exists());
    let sb = write_dataset(
        &small(b.clone(), Task::Circle, SamplingMode::GridWalker),
        &look,
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(sb.rows, 502);
    // te_dr: escape with the training randomisation; test_python_sim.py replays it through
    // the Python simulator (omnidrive_sim) and compares rewards, states and frames.
    let te = DatasetConfig {
        randomization: Some(Randomization::STANDARD),
        ..small(base.join("te_dr"), Task::Escape(EscapeVariant::Paper), SamplingMode::OnPolicy)
    };
    assert_eq!(write_dataset(&te, &look, &mut |_, _| {}).unwrap().rows, 502);

    let mut npz =
        NpzReader::new(std::fs::File::open(a.join("preprocessed_data.npz")).unwrap()).unwrap();
    let actions: Array1<i64> = npz.by_name("actions.npy").unwrap();
    let proba: Array2<f32> = npz.by_name("actions_proba.npy").unwrap();
    let starts: Array1<bool> = npz.by_name("episode_starts.npy").unwrap();
    let rewards: Array1<i64> = npz.by_name("rewards.npy").unwrap();
    assert_eq!(actions.len(), 502);
    assert_eq!(proba.dim(), (502, 4));
    assert_eq!(starts.iter().filter(|s| **s).count(), 2);
    assert!(starts[0] && starts[251]);
    assert!(rewards.iter().all(|r| (-1..=1).contains(r)));
    for row in proba.rows() {
        assert!((row.sum() - 1.0).abs() < 1e-5);
    }
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("dataset_config.json")).unwrap())
            .unwrap();
    assert_eq!(cfg["task"], "TR");
    assert_eq!(cfg["relative_pos"], false);

    let m = base.join("merged");
    let sm = merge_datasets(&[a.clone(), b.clone()], &m).unwrap();
    assert_eq!(sm.rows, 1004);
    assert_eq!(sm.episodes, 4);
    assert!(m.join("record_003/frame000250.jpg").is_file());
    let mut npz =
        NpzReader::new(std::fs::File::open(m.join("preprocessed_data.npz")).unwrap()).unwrap();
    let rewards: Array1<f64> = npz.by_name("rewards.npy").unwrap(); // int + float → float64
    assert_eq!(rewards.len(), 1004);
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(m.join("dataset_config.json")).unwrap())
            .unwrap();
    assert_eq!(cfg["merged_from"].as_array().unwrap().len(), 2);
    // the first source's env_globals.json, as robotics-rl-srl's merger copies it ...
    assert_eq!(
        std::fs::read(m.join("env_globals.json")).unwrap(),
        std::fs::read(a.join("env_globals.json")).unwrap()
    );
    // ... so the merged folder can be merged again (DisCoRL joins three tasks this way)
    let m2 = base.join("merged2");
    let sm2 = merge_datasets(&[m.clone(), b.clone()], &m2).unwrap();
    assert_eq!((sm2.rows, sm2.episodes), (1004 + 502, 6));
    assert!(m2.join("env_globals.json").is_file());

    if keep.is_none() {
        std::fs::remove_dir_all(&base).ok();
    }
}

#[test]
fn dataset_bad_inputs() {
    let look = Look::procedural();
    let d = tmp("bad");
    let cfg = DatasetConfig {
        episodes: 0,
        ..small(d.clone(), Task::Reach, SamplingMode::Random)
    };
    assert!(matches!(
        write_dataset(&cfg, &look, &mut |_, _| {}),
        Err(SimError::OutOfRange { .. })
    ));
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("x"), b"occupied").unwrap();
    let cfg = small(d.clone(), Task::Reach, SamplingMode::Random);
    assert!(matches!(
        write_dataset(&cfg, &look, &mut |_, _| {}),
        Err(SimError::Dataset { .. })
    ));
    assert!(matches!(
        "sideways".parse::<SamplingMode>(),
        Err(SimError::UnknownPolicy(_))
    ));
    assert!(matches!(
        merge_datasets(&[d.clone()], &tmp("m1")),
        Err(SimError::OutOfRange { .. })
    ));
    assert!(merge_datasets(&[tmp("nope1"), tmp("nope2")], &tmp("m2")).is_err());
    std::fs::remove_dir_all(&d).ok();
}
