//! The stage runner's checkpoints: a job stopped after some stages resumes after its last
//! completed stage (the earlier stages do not run again) and ends with the same scene as a run
//! that was never stopped; a checkpoint of another input is not used.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::sync::Mutex;

use common::*;
use zeroscene::input::{InputLimits, Intrinsics};
use zeroscene::models::Models;
use zeroscene::pipeline::state::{Checkpoints, FileCheckpoints};
use zeroscene::pipeline::{self, CancelToken, PipelineError, PipelineInput, PipelineOptions, Progress, Stage};

fn input() -> PipelineInput {
    let (w, h) = (96, 64);
    PipelineInput {
        photo: two_objects_png(w, h),
        depth: Some(two_objects_depth(w, h)),
        depth_scale: Some(0.001),
        intrinsics: Some(Intrinsics { fx: 90.0, fy: 90.0, cx: 48.0, cy: 32.0 }),
        known_length: None,
    }
}

fn options() -> PipelineOptions {
    PipelineOptions::default().with_layout_schedule(Some(2), Some(60))
}

#[test]
fn a_stopped_job_resumes_after_its_last_completed_stage() {
    let dir = temp_dir("pipeline-resume");
    let checkpoints = FileCheckpoints { path: dir.join("checkpoint.cbor") };
    let (models, limits) = (Models::embedded(), InputLimits::default());

    // Stop the run as soon as the meshes stage starts: decode .. instances are checkpointed.
    let cancel = CancelToken::default();
    let stopper = |p: Progress| {
        if p.stage == Stage::Meshes {
            cancel.cancel();
        }
    };
    let stopped = pipeline::run_stages(&input(), &options(), &models, &limits, &stopper, &cancel, Some(&checkpoints));
    assert!(matches!(stopped, Err(PipelineError::Cancelled)), "{stopped:?}");
    let saved = checkpoints.load().expect("a checkpoint after the completed stages");
    assert_eq!(saved.last_stage(), Some(Stage::Instances), "{:?}", saved.stages);

    // Resume: only meshes .. export run.
    let seen = Mutex::new(Vec::new());
    let recorder = |p: Progress| seen.lock().unwrap().push(p.stage);
    let resumed = pipeline::run_stages(
        &input(),
        &options(),
        &models,
        &limits,
        &recorder,
        &CancelToken::default(),
        Some(&checkpoints),
    )
    .unwrap();
    let stages = seen.into_inner().unwrap();
    assert_eq!(stages.first(), Some(&Stage::Meshes), "{stages:?}");
    assert!(!stages.iter().any(|s| s.index() < Stage::Meshes.index()), "a completed stage ran again: {stages:?}");
    assert_eq!(resumed.document.stages.iter().map(|s| s.stage).collect::<Vec<_>>(), Stage::ALL.to_vec());

    // The same scene as an uninterrupted run (durations aside).
    let fresh =
        pipeline::run_stages(&input(), &options(), &models, &limits, &|_: Progress| {}, &CancelToken::default(), None)
            .unwrap();
    let (mut a, mut b) = (resumed.document.clone(), fresh.document.clone());
    for s in a.stages.iter_mut().chain(b.stages.iter_mut()) {
        s.duration_ms = 0;
    }
    assert_eq!(a, b);
    assert_eq!(
        resumed.files.iter().map(|f| f.0).collect::<Vec<_>>(),
        fresh.files.iter().map(|f| f.0).collect::<Vec<_>>()
    );
    let glb = |o: &pipeline::PipelineOutput| {
        o.files.iter().find(|f| f.0 == pipeline::AssetFile::SceneGlb).map(|f| f.1.clone())
    };
    assert_eq!(glb(&resumed), glb(&fresh), "the same GLB");

    // A checkpoint of another input is ignored: everything runs.
    let mut other = input();
    other.intrinsics = Some(Intrinsics { fx: 95.0, fy: 95.0, cx: 48.0, cy: 32.0 });
    let seen = Mutex::new(Vec::new());
    let recorder = |p: Progress| seen.lock().unwrap().push(p.stage);
    pipeline::run_stages(&other, &options(), &models, &limits, &recorder, &CancelToken::default(), Some(&checkpoints))
        .unwrap();
    assert_eq!(seen.into_inner().unwrap().first(), Some(&Stage::Decode));
}

#[test]
fn every_stage_is_described_as_data() {
    let specs = &pipeline::stages::STAGES;
    assert_eq!(specs.iter().map(|s| s.stage).collect::<Vec<_>>(), Stage::ALL.to_vec(), "one spec per stage, in order");
    // Every input of a stage is the job's input or an output of an earlier stage.
    for (k, spec) in specs.iter().enumerate() {
        for input in spec.inputs {
            let made_before = *input == "input" || specs[..k].iter().any(|s| s.outputs.contains(input));
            assert!(made_before, "{:?} reads {input}, which no earlier stage makes", spec.stage);
        }
        assert!(!spec.outputs.is_empty(), "{:?} makes nothing", spec.stage);
    }
}
