//! `schema::learn` and `schema::source`: the train command's pipeline as a library. Its defaults
//! are the ones `bodyschema train` has always used, bad settings are refused by name before any
//! data are made, and a run writes its schema, reports its epochs and can be stopped.

use crate::common::chain;
use bodyschema::schema::fit::{MlpRecipe, Recipe, default_split};
use bodyschema::schema::learn::{
    ChainSettings, Event, HybridSettings, KindSettings, LearnRequest, LearntDetails, MlpSettings,
    checkpoint_path, learn,
};
use bodyschema::schema::source::{Babbling, DataSource};
use bodyschema::schema::train::{Method, SplitSizes, TrainParams};
use bodyschema::schema::{Schema, SchemaKind};

fn babbling(samples: usize) -> DataSource {
    DataSource::Babble(Babbling {
        samples: Some(samples),
        ..Babbling::new(chain("icub", "right_arm"))
    })
}

fn small_mlp() -> MlpSettings {
    MlpSettings {
        hidden: Some(vec![8]),
        method: Some(Method::Lm),
        lm_epochs: Some(3),
        max_fail: Some(100),
        ..MlpSettings::default()
    }
}

#[test]
fn the_defaults_are_the_train_commands() {
    // 140,000 babbled samples split 100k/20k/20k (the paper's), as `train --kind mlp` always did.
    assert_eq!(
        default_split(140_000),
        SplitSizes {
            train: 100_000,
            val: 20_000,
            test: 20_000
        }
    );
    assert_eq!(
        default_split(10),
        SplitSizes {
            train: 7,
            val: 1,
            test: 1
        }
    );
    let samples = |k| KindSettings::default_for(k).default_samples();
    assert_eq!(samples(SchemaKind::Chain), 2_000);
    assert_eq!(samples(SchemaKind::Hybrid), 5_000);
    assert_eq!(samples(SchemaKind::Mlp), 140_000);

    // With no flag, the MLP trains by its recipe's schedule, seed 1.
    let data = bodyschema::babble::babble(
        &chain("icub", "right_arm").with_points(&["r_palm"]).unwrap(),
        &bodyschema::babble::BabbleParams {
            samples: 50,
            ..Default::default()
        },
    )
    .unwrap();
    let auto = MlpRecipe::automatic(&data);
    assert_eq!(auto.samples, 140_000);
    assert_eq!(MlpSettings::default().train_params(100_000), auto.params);
    assert_eq!(auto.params.method, Method::AdamLm);
    assert_eq!(auto.params.curvature_samples, Some(10_000));
    assert_eq!(auto.params.time_limit_s, Some(900.0));
    assert_eq!((auto.params.adam_epochs, auto.params.max_fail), (30, 8));
    let paper = MlpSettings {
        recipe: Recipe::Paper,
        ..MlpSettings::default()
    };
    assert_eq!(
        paper.train_params(100_000),
        TrainParams {
            adam_epochs: 30,
            ..TrainParams::default()
        }
    );
    // A JᵀJ subset as large as the training set is all of it.
    assert_eq!(
        MlpSettings::default()
            .train_params(10_000)
            .curvature_samples,
        None
    );
    // The chain fit's and the hybrid's defaults.
    assert_eq!(
        ChainSettings::default().fit_params(),
        bodyschema::schema::chain_fit::ChainFitParams::default()
    );
    let h = HybridSettings::default().train_params();
    assert_eq!(h.method, Method::AdamLm);
    assert_eq!(
        (h.lm_epochs, h.adam_epochs, h.max_fail, h.time_limit_s),
        (100, 30, 6, Some(60.0))
    );
    assert_eq!(HybridSettings::default().hidden, vec![16, 16]);
}

#[test]
fn bad_settings_are_refused_by_name_before_any_data_are_made() {
    let mlp = |f: fn(&mut MlpSettings)| {
        let mut s = MlpSettings::default();
        f(&mut s);
        KindSettings::Mlp(s)
    };
    let cases: Vec<(KindSettings, &str)> = vec![
        (
            mlp(|s| {
                s.method = Some(Method::Lm);
                s.lm_epochs = Some(0);
            }),
            "untrained schema",
        ),
        (mlp(|s| s.curvature_samples = Some(0)), "curvature_samples"),
        (mlp(|s| s.steps_per_curvature = 0), "steps_per_curvature"),
        (mlp(|s| s.mu_dec = 2.0), "mu_dec"),
        (mlp(|s| s.mu_inc = 1.0), "mu_inc"),
        (mlp(|s| s.mu_init = f64::NAN), "mu_init"),
        (mlp(|s| s.time_limit_min = Some(-1.0)), "time_limit_min"),
        (mlp(|s| s.hidden = Some(vec![8, 0])), "hidden layer 2"),
        (
            mlp(|s| {
                s.split = Some(SplitSizes {
                    train: 10,
                    val: 0,
                    test: 1,
                })
            }),
            "split 10/0/1",
        ),
        (
            mlp(|s| {
                s.hidden = Some(vec![8, 8, 8]);
                s.activations = Some(vec![
                    bodyschema::schema::Activation::Sin,
                    bodyschema::schema::Activation::Tanh,
                ]);
            }),
            "2 hidden activations for 3 hidden layers",
        ),
        (
            mlp(|s| {
                s.init = Some("x.safetensors".into());
                s.hidden = Some(vec![8]);
            }),
            "init x.safetensors",
        ),
        (
            KindSettings::Chain(ChainSettings {
                starts: 0,
                ..ChainSettings::default()
            }),
            "starts = 0",
        ),
        (
            KindSettings::Hybrid(HybridSettings {
                time_limit_min: 0.0,
                ..HybridSettings::default()
            }),
            "time_limit_min",
        ),
        (
            KindSettings::Hybrid(HybridSettings {
                hidden: vec![0],
                ..HybridSettings::default()
            }),
            "hidden layer 1",
        ),
    ];
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.safetensors");
    for (settings, needle) in cases {
        let e = settings.validate().unwrap_err().to_string();
        assert!(e.contains(needle), "{needle}: {e}");
        // learn() checks them first: a babbling far too large is never started.
        let request = LearnRequest {
            source: babbling(1_000_000_000),
            settings,
            out: out.clone(),
            command: None,
        };
        let e = learn(&request, &mut |_| true).unwrap_err().to_string();
        assert!(e.contains(needle), "{needle}: {e}");
        assert!(!out.exists());
    }
}

#[test]
fn an_mlp_run_reports_its_epochs_writes_its_schema_and_can_be_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s.safetensors");
    let request = LearnRequest {
        source: babbling(700),
        settings: KindSettings::Mlp(small_mlp()),
        out: out.clone(),
        command: Some("test".into()),
    };
    let (mut begun, mut epochs, mut fitted) = (None, 0, 0);
    let learnt = learn(&request, &mut |e| {
        match e {
            Event::MlpBegins {
                split,
                layers,
                total_epochs,
                ..
            } => begun = Some((split, layers.to_vec(), total_epochs)),
            Event::Epoch { done, .. } => {
                epochs += 1;
                assert_eq!(done, epochs);
                // The checkpoint is written after the event.
                assert_eq!(checkpoint_path(&out).exists(), done > 1);
            }
            Event::Fitted => fitted += 1,
            _ => {}
        }
        true
    })
    .unwrap();
    assert_eq!(
        begun,
        Some((
            SplitSizes {
                train: 500,
                val: 100,
                test: 100
            },
            vec![7, 8, 3],
            3
        ))
    );
    assert_eq!((epochs, fitted), (3, 1));
    // Written, scored against the description, the checkpoint gone.
    let saved = Schema::load(&out).unwrap();
    assert_eq!(saved.mlp().unwrap(), learnt.schema.mlp().unwrap());
    assert!(!checkpoint_path(&out).exists());
    let t = &saved.meta.training;
    assert_eq!(t.command.as_deref(), Some("test"));
    assert_eq!(t.data.as_deref(), Some(learnt.data_description.as_str()));
    assert!(learnt.data_description.starts_with("700 samples babbled"));
    assert_eq!(t.details["split"]["train"], 500);
    let recorded = t.details["whole_range_rmse_mm"].as_f64().unwrap();
    assert!((recorded - learnt.score.as_ref().unwrap().rmse_mm).abs() < 1e-9);
    let LearntDetails::Mlp { state, best, .. } = &learnt.details else {
        panic!("an MLP run")
    };
    assert_eq!(state.history.len(), 3);
    assert!(best.is_some());

    // The callback stops the run, keeping the best weights; the checkpoint is kept on request.
    let kept = dir.path().join("kept.safetensors");
    let request = LearnRequest {
        out: kept.clone(),
        settings: KindSettings::Mlp(MlpSettings {
            keep_checkpoint: true,
            ..small_mlp()
        }),
        ..request
    };
    let learnt = learn(&request, &mut |e| {
        !matches!(e, Event::Epoch { done: 2, .. })
    })
    .unwrap();
    let LearntDetails::Mlp { state, .. } = &learnt.details else {
        panic!("an MLP run")
    };
    assert_eq!(state.history.len(), 2);
    assert_eq!(state.stop_reason, "stopped by the observer");
    assert!(kept.exists() && checkpoint_path(&kept).exists());
}

#[test]
fn a_data_set_file_is_checked_against_the_robot_named_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("d.csv");
    let c = chain("icub", "right_arm").with_points(&["r_palm"]).unwrap();
    let data = bodyschema::babble::babble(
        &c,
        &bodyschema::babble::BabbleParams {
            samples: 300,
            ..Default::default()
        },
    )
    .unwrap();
    data.write(&csv).unwrap();
    let loaded = DataSource::File {
        path: csv.clone(),
        robot: None,
    }
    .load(0)
    .unwrap();
    // The sidecar names a built-in robot: its description comes with the data.
    assert_eq!((&loaded.data.q, &loaded.data.x), (&data.q, &data.x));
    assert_eq!(
        loaded.body.unwrap().point_names().collect::<Vec<_>>(),
        ["r_palm"]
    );
    assert!(loaded.description.contains("(300 samples)"));
    let e = DataSource::File {
        path: csv,
        robot: Some(chain("icub", "right_arm_torso")),
    }
    .load(0)
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("the data's joints") && e.contains("torso_pitch"),
        "{e}"
    );
}
