//! The network's Jacobians against finite differences, the schema file, and training.

use crate::common;

use bodyschema::babble::{BabbleParams, babble};
use bodyschema::schema::train::{Method, Prepared, SplitSizes, TrainParams, TrainState, train};
use bodyschema::schema::{Activation, Network, Scaling, Schema, SchemaMeta, Training};
use common::*;
use nalgebra::DMatrix;
use rand::RngExt;

fn scaled_net(act: Activation, seed: u64) -> Network {
    let mut net = Network::new(&[10, 12, 9, 3], &[act, act, Activation::Linear], seed).unwrap();
    net.input = Scaling {
        offset: (0..10).map(|i| 0.1 * i as f64).collect(),
        scale: (0..10).map(|i| 0.5 + 0.1 * i as f64).collect(),
    };
    net.output = Scaling {
        offset: vec![0.1, -0.2, 0.3],
        scale: vec![0.4, 0.4, 0.4],
    };
    net
}

#[test]
fn network_jacobian_equals_finite_differences() {
    let mut rng = rng(1);
    for act in [Activation::Tanh, Activation::Logistic, Activation::Sin] {
        let net = scaled_net(act, 3);
        let mut ws = net.workspace();
        for _ in 0..20 {
            let q: Vec<f64> = (0..10).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
            let mut x = [0.0; 3];
            let mut j = DMatrix::zeros(3, 10);
            net.jacobian(&mut ws, &q, &mut x, &mut j);
            let fd = finite_difference_jacobian(|q, x| net.forward(&mut ws, q, x), &q, 3, 1e-5);
            let e = (&j - &fd).norm() / j.norm();
            assert!(e <= 1e-7, "{act:?}: relative error {e}");
        }
    }
}

#[test]
fn vector_jacobian_product_equals_jacobian_transpose_times_force() {
    let net = scaled_net(Activation::Tanh, 4);
    let mut ws = net.workspace();
    let q = [0.3, -0.2, 0.5, 0.1, 0.9, -0.7, 0.2, 0.0, 0.4, -0.1];
    let f = [1.5, -0.3, 2.0];
    let (mut x, mut x2) = ([0.0; 3], [0.0; 3]);
    let mut j = DMatrix::zeros(3, 10);
    net.jacobian(&mut ws, &q, &mut x, &mut j);
    let mut t = [0.0; 10];
    net.vjp(&mut ws, &q, &f, &mut x2, &mut t);
    assert_eq!(x, x2);
    let jt_f = j.transpose() * nalgebra::DVector::from_row_slice(&f);
    for i in 0..10 {
        assert!((t[i] - jt_f[i]).abs() <= 1e-12 * jt_f.norm());
    }
}

#[test]
fn parameter_jacobian_and_gradient_equal_finite_differences() {
    let mut net = Network::new(
        &[4, 5, 6, 4, 3],
        &[
            Activation::Sin,
            Activation::Tanh,
            Activation::Logistic,
            Activation::Linear,
        ],
        9,
    )
    .unwrap();
    let u = [0.2, -0.5, 0.9, 0.1];
    let target = [0.3, -0.1, 0.2];
    let p = net.n_params();
    let mut ws = net.workspace();
    let mut rows = vec![0.0; 3 * p];
    net.param_jacobian(&mut ws, &u, &mut rows);
    let out: Vec<f64> = ws.output_normalized().to_vec();
    let mut grad = vec![0.0; p];
    let mut scratch = vec![0.0; p];
    net.accumulate_gradient(&mut ws, &u, &target, &mut grad, &mut scratch);
    let theta = net.params();
    let h = 1e-6;
    for k in 0..p {
        let mut t = theta.clone();
        t[k] += h;
        net.set_params(&t);
        let plus = net.forward_normalized(&mut ws, &u).to_vec();
        t[k] -= 2.0 * h;
        net.set_params(&t);
        let minus = net.forward_normalized(&mut ws, &u).to_vec();
        let mut g_fd = 0.0;
        for r in 0..3 {
            let d = (plus[r] - minus[r]) / (2.0 * h);
            assert!((rows[r * p + k] - d).abs() < 1e-7, "param {k} output {r}");
            g_fd += (out[r] - target[r]) * d;
        }
        assert!((grad[k] - g_fd).abs() < 1e-7, "gradient {k}");
    }
}

#[test]
fn batched_loss_and_gradient_equal_the_per_sample_sums() {
    // Training's batched pass (matrix products over rows of samples) against the per-sample
    // reverse pass already checked against finite differences above, with a partial batch.
    let net = Network::new(
        &[4, 6, 7, 5, 3],
        &[
            Activation::Sin,
            Activation::Tanh,
            Activation::Logistic,
            Activation::Linear,
        ],
        11,
    )
    .unwrap();
    let mut rng = rng(5);
    let n = 37;
    let u: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..4).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect())
        .collect();
    let z: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..3).map(|_| rng.random::<f64>() - 0.5).collect())
        .collect();
    let p = net.n_params();
    let (mut ws, mut g, mut scratch) = (net.workspace(), vec![0.0; p], vec![0.0; p]);
    let mut loss = 0.0;
    for i in 0..n {
        loss += net.accumulate_gradient(&mut ws, &u[i], &z[i], &mut g, &mut scratch);
    }
    let mut bws = net.batch_workspace(64);
    let mut bg = vec![0.0; p];
    let bloss = net.batch_loss_and_gradient(&mut bws, n, |i| (&u[i], &z[i]), &mut bg);
    assert!((bloss - loss).abs() <= 1e-12 * loss, "{bloss} vs {loss}");
    let scale = g.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for k in 0..p {
        assert!(
            (bg[k] - g[k]).abs() <= 1e-12 * scale,
            "gradient {k}: {} vs {}",
            bg[k],
            g[k]
        );
    }
    let only = net.batch_loss(&mut bws, n, |i| (&u[i], &z[i]));
    assert!((only - loss).abs() <= 1e-12 * loss);
}

fn meta(robot: &str, chain: &str, joints: Vec<String>, points: &[&str]) -> SchemaMeta {
    SchemaMeta {
        robot: robot.into(),
        chain: chain.into(),
        joints,
        outputs: points
            .iter()
            .flat_map(|p| ["x", "y", "z"].map(|c| format!("{p}_{c}")))
            .collect(),
        input_unit: "rad".into(),
        output_unit: "m".into(),
        training: {
            let mut t = Training::default();
            t.record("note", serde_json::json!("test"));
            t
        },
    }
}

#[test]
fn schema_file_round_trips_and_rejects_bad_files() {
    let c = chain("icub", "right_arm_torso")
        .with_points(&["r_palm"])
        .unwrap();
    let schema = Schema::mlp_schema(
        scaled_net(Activation::Tanh, 5),
        meta(
            "icub",
            "right_arm_torso",
            c.joint_names().map(String::from).collect(),
            &["r_palm"],
        ),
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.safetensors");
    schema.save(&path).unwrap();
    let back = Schema::load(&path).unwrap();
    assert_eq!(back, schema);
    back.check_chain(&c).unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let bad = dir.path().join("bad.safetensors");
    std::fs::write(&bad, &bytes[..bytes.len() - 100]).unwrap();
    let e = Schema::load(&bad).unwrap_err().to_string();
    assert!(
        e.contains("bad.safetensors") && e.contains("truncated"),
        "{e}"
    );
    let mut corrupt = bytes.clone();
    corrupt[10] = b'#';
    std::fs::write(&bad, &corrupt).unwrap();
    assert!(Schema::load(&bad).is_err());
    std::fs::write(&bad, b"").unwrap();
    assert!(Schema::load(&bad).is_err());

    // Mismatched robot, joint count and points.
    let e = back
        .check_chain(
            &chain("icub-v2", "right_arm_torso")
                .with_points(&["r_palm"])
                .unwrap(),
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("'icub'") && e.contains("icub-v2"), "{e}");
    let e = back
        .check_chain(&chain("icub", "right_arm").with_points(&["r_palm"]).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("joints"), "{e}");
    let e = back
        .check_chain(&c.with_points(&["r_wrist"]).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("points"), "{e}");
}

/// 1,400 babbled samples of the iCub right arm's palm.
fn small_data() -> bodyschema::babble::Dataset {
    let c = chain("icub", "right_arm").with_points(&["r_palm"]).unwrap();
    babble(
        &c,
        &BabbleParams {
            samples: 1400,
            seed: 2,
            ..BabbleParams::default()
        },
    )
    .unwrap()
}

fn small_problem() -> (Network, Prepared) {
    let d = small_data();
    let prepared = Prepared::split(
        &d,
        SplitSizes {
            train: 1000,
            val: 200,
            test: 200,
        },
        1,
    )
    .unwrap();
    let net = Network::new(&[7, 16, 3], &[Activation::Tanh, Activation::Linear], 1).unwrap();
    (net, prepared)
}

/// Train from a fresh state without reporting; returns the final state.
fn train_quietly(net: &mut Network, data: &Prepared, params: &TrainParams) -> TrainState {
    let mut state = TrainState::new(net, params);
    train(
        net,
        data,
        params,
        &mut state,
        &mut |_: &Network, _: &TrainState| Ok(true),
    )
    .unwrap();
    state
}

fn run(method: Method, epochs: usize) -> (Network, TrainState) {
    let (mut net, data) = small_problem();
    let params = TrainParams {
        method,
        lm_epochs: epochs,
        adam_epochs: epochs,
        adam_batch: 32,
        max_fail: 100,
        ..TrainParams::default()
    };
    let state = train_quietly(&mut net, &data, &params);
    (net, state)
}

#[test]
fn levenberg_marquardt_learns_and_is_reproducible() {
    let (net, state) = run(Method::Lm, 25);
    let first = &state.history[0];
    let best = state.best_val;
    assert!(
        best < first.val_rmse_mm / 5.0,
        "val {} -> {best}",
        first.val_rmse_mm
    );
    assert_eq!(state.history.len(), 25);
    // The best validation epoch's weights are the ones returned.
    assert_eq!(net.params(), state.best_params);
    let (again, _) = run(Method::Lm, 25);
    assert_eq!(net.params(), again.params());
}

/// The gain-ratio damping rule: every LM epoch lowers the training error, it learns as the
/// classic rule does, and an impossible damping schedule is refused by name.
#[test]
fn gain_ratio_damping_learns_and_bad_schedules_are_refused() {
    use bodyschema::schema::train::MuUpdate;
    let (mut net, data) = small_problem();
    let params = TrainParams {
        lm_epochs: 25,
        max_fail: 100,
        mu_update: MuUpdate::GainRatio,
        ..TrainParams::default()
    };
    let state = train_quietly(&mut net, &data, &params);
    assert_eq!(state.history.len(), 25);
    for w in state.history.windows(2) {
        assert!(w[1].train_rmse_mm < w[0].train_rmse_mm, "{w:?}");
    }
    let (mut net, data) = small_problem();
    let classic = train_quietly(
        &mut net,
        &data,
        &TrainParams {
            mu_update: MuUpdate::Classic,
            ..params.clone()
        },
    );
    let (g, c) = (state.best_val, classic.best_val);
    assert!(
        g < state.history[0].val_rmse_mm / 5.0 && g < 1.5 * c,
        "{g} vs classic {c}"
    );

    for (mu_dec, mu_inc) in [(0.0, 10.0), (1.5, 10.0), (0.1, 1.0), (0.1, f64::NAN)] {
        let (mut net, data) = small_problem();
        let bad = TrainParams {
            mu_dec,
            mu_inc,
            ..params.clone()
        };
        let mut st = TrainState::new(&net, &bad);
        let e = train(
            &mut net,
            &data,
            &bad,
            &mut st,
            &mut |_: &Network, _: &TrainState| Ok(true),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("mu_dec") && e.contains("mu_inc"), "{e}");
    }
}

#[test]
fn geodesic_acceleration_learns_at_least_as_well_per_epoch() {
    let (mut net, data) = small_problem();
    let params = TrainParams {
        lm_epochs: 25,
        max_fail: 100,
        geodesic_acceleration: true,
        ..TrainParams::default()
    };
    let state = train_quietly(&mut net, &data, &params);
    assert_eq!(state.history.len(), 25);
    for w in state.history.windows(2) {
        assert!(w[1].train_rmse_mm < w[0].train_rmse_mm, "{w:?}");
    }
    let (mut net, data) = small_problem();
    let plain = train_quietly(
        &mut net,
        &data,
        &TrainParams {
            geodesic_acceleration: false,
            ..params.clone()
        },
    );
    let (g, p) = (state.best_val, plain.best_val);
    assert!(
        g < state.history[0].val_rmse_mm / 5.0 && g < 1.5 * p,
        "{g} vs plain {p}"
    );
}

#[test]
fn sin_hidden_layers_learn_and_activation_lists_are_checked() {
    use bodyschema::schema::fit::network_for;
    let d = small_data();
    let e = network_for(&d, &[8, 8, 8], &[Activation::Sin, Activation::Tanh], 1)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("2 hidden activations for 3 hidden layers"),
        "{e}"
    );
    let e = network_for(&d, &[8], &[Activation::Linear], 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("linear"), "{e}");
    let mut net = network_for(&d, &[16, 12], &[Activation::Sin, Activation::Tanh], 1).unwrap();
    let acts: Vec<Activation> = net.layers.iter().map(|l| l.activation).collect();
    assert_eq!(
        acts,
        [Activation::Sin, Activation::Tanh, Activation::Linear]
    );
    let (_, data) = small_problem();
    let params = TrainParams {
        lm_epochs: 25,
        max_fail: 100,
        ..TrainParams::default()
    };
    let state = train_quietly(&mut net, &data, &params);
    let first = state.history[0].val_rmse_mm;
    assert!(
        state.best_val < first / 5.0,
        "val {first} -> {}",
        state.best_val
    );
}

#[test]
fn adam_learns() {
    let (mut net, data) = small_problem();
    net.input = data.input.clone();
    net.output = data.output.clone();
    let half_sq = bodyschema::schema::train::half_squared_error(&net, &data.val);
    // Untrained RMSE in mm (one point per sample).
    let initial = (2.0 * half_sq / data.val.len() as f64).sqrt() * data.output.scale[0] * 1e3;
    let params = TrainParams {
        method: Method::Adam,
        adam_epochs: 60,
        adam_batch: 32,
        adam_lr: 1e-2,
        ..TrainParams::default()
    };
    let state = train_quietly(&mut net, &data, &params);
    assert!(
        state.best_val < initial / 3.0,
        "{initial} -> {}",
        state.best_val
    );
}

#[test]
fn early_stopping_keeps_the_best_validation_weights() {
    let (mut net, data) = small_problem();
    let params = TrainParams {
        lm_epochs: 200,
        max_fail: 2,
        ..TrainParams::default()
    };
    let state = train_quietly(&mut net, &data, &params);
    let best = state
        .history
        .iter()
        .map(|r| r.val_rmse_mm)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(best, state.best_val);
    // The weights returned are the best epoch's, not the last one's.
    assert_eq!(net.params(), state.best_params);
    // With 1,000 samples and 200 epochs the validation error turns up before the epoch limit;
    // training stops exactly `max_fail` epochs after the best one.
    assert!(
        state.stop_reason.contains("validation"),
        "{}",
        state.stop_reason
    );
    let best_epoch = state
        .history
        .iter()
        .position(|r| r.val_rmse_mm == best)
        .unwrap()
        + 1;
    assert_eq!(state.history.len(), best_epoch + params.max_fail);
}

/// kill -9 in the middle of a run, then --resume: the same weights as a run never interrupted.
#[test]
fn resume_after_kill_gives_the_same_weights_as_an_uninterrupted_run() {
    use std::process::Command;
    let dir = tempfile::tempdir().unwrap();
    let exe = env!("CARGO_BIN_EXE_bodyschema");
    let args = |out: &std::path::Path| -> Vec<String> {
        [
            "train",
            "--kind",
            "mlp",
            "icub",
            "--chain",
            "right_arm",
            "--samples",
            "3000",
            "--split",
            "2000,500,500",
            "--hidden",
            "24",
            "--method",
            "adam-lm",
            "--adam-epochs",
            "4",
            "--epochs",
            "12",
            "--max-fail",
            "100",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.display().to_string()])
        .collect()
    };
    let whole = dir.path().join("whole.safetensors");
    let o = Command::new(exe).args(args(&whole)).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let cut = dir.path().join("cut.safetensors");
    let ckpt = dir.path().join("cut.safetensors.ckpt");
    let mut child = Command::new(exe)
        .args(args(&cut))
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for a checkpoint past the Adam phase, then kill without warning.
    let t = std::time::Instant::now();
    loop {
        if let Ok(f) = bodyschema::schema::file::SchemaFile::read(&ckpt)
            && f.metadata["train_state"].contains("\"lm_epochs_done\":3")
        {
            break;
        }
        assert!(t.elapsed().as_secs() < 120, "no checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!cut.exists(), "the run was killed before it finished");
    let mut resumed = args(&cut);
    resumed.push("--resume".into());
    let o = Command::new(exe).args(&resumed).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let a = Schema::load(&whole).unwrap();
    let b = Schema::load(&cut).unwrap();
    assert_eq!(a.mlp().unwrap(), b.mlp().unwrap());
    assert!(!ckpt.exists());

    // Resuming with other settings is refused, naming what differs.
    let other = dir.path().join("other.safetensors");
    std::fs::copy(&whole, dir.path().join("other.safetensors.ckpt")).unwrap();
    let mut bad = args(&other);
    bad.push("--resume".into());
    let o = Command::new(exe).args(&bad).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        err.contains("checkpoint") && err.contains("run_identity"),
        "{err}"
    );
}

/// train --init continues a schema: same scaling, and its first accepted LM step improves on
/// the weights it started from; mismatched schemas and architecture flags are refused.
#[test]
fn init_continues_a_schema_from_its_weights() {
    use std::process::Command;
    let dir = tempfile::tempdir().unwrap();
    let exe = env!("CARGO_BIN_EXE_bodyschema");
    let base = |chain: &str, out: &std::path::Path, extra: &[&str]| -> std::process::Output {
        let mut args: Vec<String> = [
            "train",
            "--kind",
            "mlp",
            "icub",
            "--chain",
            chain,
            "--samples",
            "2500",
            "--split",
            "1500,500,500",
            "--method",
            "lm",
            "--epochs",
            "5",
            "--max-fail",
            "100",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        args.extend(extra.iter().map(|s| s.to_string()));
        args.push("--out".into());
        args.push(out.display().to_string());
        Command::new(exe).args(&args).output().unwrap()
    };
    let first = dir.path().join("first.safetensors");
    let o = base("right_arm", &first, &["--hidden", "16"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let more = dir.path().join("more.safetensors");
    let init = first.display().to_string();
    let o = base("right_arm", &more, &["--init", &init]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let (a, b) = (Schema::load(&first).unwrap(), Schema::load(&more).unwrap());
    assert_eq!(a.mlp().unwrap().sizes(), b.mlp().unwrap().sizes());
    assert_eq!(a.mlp().unwrap().input, b.mlp().unwrap().input);
    assert_eq!(a.mlp().unwrap().output, b.mlp().unwrap().output);
    let started = a.meta.training.details["best_epoch"]["train_rmse_mm"]
        .as_f64()
        .unwrap();
    let first_step = b.meta.training.history[0].train_rmse_mm;
    assert!(first_step < started, "{first_step} vs {started} mm");
    assert_eq!(
        b.meta.training.details["init"]["schema"].as_str(),
        Some(init.as_str())
    );

    let err = |o: std::process::Output| {
        assert_eq!(o.status.code(), Some(2));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let bad = dir.path().join("bad.safetensors");
    let e = err(base(
        "right_arm",
        &bad,
        &["--init", &init, "--hidden", "16"],
    ));
    assert!(e.contains("leave out --hidden, --activation"), "{e}");
    let e = err(base("right_arm_torso", &bad, &["--init", &init]));
    assert!(
        e.contains("the schema's joints") && e.contains("torso_pitch"),
        "{e}"
    );
    assert!(!bad.exists());
}

#[test]
fn schema_report_pipeline_writes_tables_and_figures() {
    use bodyschema::report::ReportDir;
    use bodyschema::report::schema_tables::{write_table1, write_table2};
    use bodyschema::tasks::experiments::schema::{SchemaReportConfig, table1, table2};
    let dir = tempfile::tempdir().unwrap();
    let out = ReportDir::create(dir.path()).unwrap();
    let cfg = SchemaReportConfig::icub().quick();
    let mut log = |_: &str| {};
    // The experiment, then its report, as `bodyschema report table1` runs them.
    let t1 = table1(&cfg, &mut log).unwrap();
    write_table1(&cfg, &t1, &out, "test").unwrap();
    let r = &t1.draws;
    assert_eq!(r.len(), cfg.draws);
    for r in r {
        // The statistics are consistent: RMSE² = mean² + std², and training improved on the data.
        assert!(
            (r.test.rmse_mm.powi(2) - r.test.mean_mm.powi(2) - r.test.std_mm.powi(2)).abs()
                < 1e-6 * r.test.rmse_mm.powi(2)
        );
        assert!(r.train.max_mm >= r.train.rmse_mm);
    }
    for f in [
        "table1.md",
        "table1.csv",
        "fig4_curves.svg",
        "fig4_regression.svg",
        "best.safetensors",
    ] {
        assert!(out.path(f).exists(), "{f}");
    }
    let md = std::fs::read_to_string(out.path("table1.md")).unwrap();
    assert!(md.contains("paper (mean of 5)") && md.contains("0.81"));
    let svg = std::fs::read_to_string(out.path("fig4_curves.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("validation"));
    let t2 = table2(&cfg, &mut log).unwrap();
    write_table2(&cfg, &t2, &out, "test").unwrap();
    assert_eq!(
        t2.draws.iter().map(|r| r.train_size).collect::<Vec<_>>(),
        cfg.table2_sizes
    );
}

#[test]
fn batched_forward_and_jacobian_equal_the_single_sample_ones() {
    let net = scaled_net(Activation::Tanh, 6);
    let mut rng = rng(12);
    let n = 1000;
    let q: Vec<f64> = (0..n * 10)
        .map(|_| 2.0 * rng.random::<f64>() - 1.0)
        .collect();
    let mut x = vec![0.0; n * 3];
    let mut xj = vec![0.0; n * 3];
    let mut jac = vec![0.0; n * 30];
    net.forward_batch(&q, &mut x);
    net.jacobian_batch(&q, &mut xj, &mut jac);
    assert_eq!(x, xj);
    let mut ws = net.workspace();
    let (mut x1, mut j1) = ([0.0; 3], DMatrix::zeros(3, 10));
    for i in (0..n).step_by(97) {
        net.jacobian(&mut ws, &q[i * 10..(i + 1) * 10], &mut x1, &mut j1);
        assert_eq!(&x[i * 3..i * 3 + 3], &x1);
        for r in 0..3 {
            for c in 0..10 {
                assert_eq!(jac[i * 30 + r * 10 + c], j1[(r, c)]);
            }
        }
    }
}

/// Joints 0 and 2 of five as (sin, cos), the others linear and scaled.
fn encoded_net(seed: u64) -> Network {
    use bodyschema::schema::JointEncoding::{Linear, Periodic};
    let enc = [Periodic, Linear, Periodic, Linear, Linear];
    let mut net = Network::with_encoding(
        &[7, 11, 9, 3],
        &[Activation::Sin, Activation::Tanh, Activation::Linear],
        &enc,
        seed,
    )
    .unwrap();
    net.input.offset[1] = 0.3;
    net.input.scale[3] = 0.7;
    net.output.scale = vec![0.4; 3];
    net
}

#[test]
fn encoded_network_jacobian_equals_finite_differences_and_is_periodic() {
    use bodyschema::schema::compiled::CompiledNetwork;
    let net = encoded_net(7);
    net.validate().unwrap();
    assert_eq!((net.n_inputs(), net.n_features()), (5, 7));
    let c = CompiledNetwork::new(&net);
    let (mut ws, mut cws) = (net.workspace(), c.workspace());
    let mut r = rng(3);
    for _ in 0..20 {
        let q: Vec<f64> = (0..5).map(|_| 8.0 * r.random::<f64>() - 4.0).collect();
        let (mut x, mut xc) = ([0.0; 3], [0.0; 3]);
        let mut j = DMatrix::zeros(3, 5);
        net.jacobian(&mut ws, &q, &mut x, &mut j);
        let fd = finite_difference_jacobian(|q, x| net.forward(&mut ws, q, x), &q, 3, 1e-5);
        let e = (&j - &fd).norm() / j.norm();
        assert!(e <= 1e-7, "relative error {e}");
        let mut jc = [0.0; 15];
        c.jacobian(&mut cws, &q, &mut xc, &mut jc);
        for k in 0..3 {
            assert!((x[k] - xc[k]).abs() <= 1e-12);
            for i in 0..5 {
                assert!((j[(k, i)] - jc[k * 5 + i]).abs() <= 1e-10 * j.norm());
            }
        }
        // A periodic joint one turn on gives the same point; a linear one does not.
        let mut q2 = q.clone();
        q2[0] += std::f64::consts::TAU;
        q2[2] -= std::f64::consts::TAU;
        let mut x2 = [0.0; 3];
        net.forward(&mut ws, &q2, &mut x2);
        assert!((0..3).all(|k| (x[k] - x2[k]).abs() <= 1e-9));
        q2[1] += std::f64::consts::TAU;
        net.forward(&mut ws, &q2, &mut x2);
        assert!((0..3).any(|k| (x[k] - x2[k]).abs() > 1e-6));
    }
    // The vector–Jacobian product agrees with Jᵀ f.
    let q = [0.3, -0.2, 2.5, 0.1, 0.9];
    let f = [1.5, -0.3, 2.0];
    let mut j = DMatrix::zeros(3, 5);
    let (mut x, mut t) = ([0.0; 3], [0.0; 5]);
    net.jacobian(&mut ws, &q, &mut x, &mut j);
    net.vjp(&mut ws, &q, &f, &mut x, &mut t);
    let jt_f = j.transpose() * nalgebra::DVector::from_row_slice(&f);
    assert!((0..5).all(|i| (t[i] - jt_f[i]).abs() <= 1e-12 * jt_f.norm()));
}

#[test]
fn encoded_schema_file_round_trips_and_an_inconsistent_encoding_is_refused() {
    let joints: Vec<String> = (0..5).map(|i| format!("j{i}")).collect();
    let schema = Schema::mlp_schema(encoded_net(2), meta("r", "c", joints.clone(), &["p"]));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("e.safetensors");
    schema.save(&path).unwrap();
    let back = Schema::load(&path).unwrap();
    assert_eq!(back, schema);
    assert_eq!(back.n_inputs(), 5);
    // A first layer of the wrong width for the encoding, and an unknown encoding name.
    let mut wrong = encoded_net(2);
    wrong.encoding[1] = bodyschema::schema::JointEncoding::Periodic;
    assert!(
        wrong
            .validate()
            .unwrap_err()
            .to_string()
            .contains("encoding")
    );
    let bytes = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    let at = text.find("periodic").unwrap();
    let mut bad = bytes.clone();
    bad[at..at + 8].copy_from_slice(b"circular");
    let bad_path = dir.path().join("bad.safetensors");
    std::fs::write(&bad_path, &bad).unwrap();
    let e = Schema::load(&bad_path).unwrap_err().to_string();
    assert!(
        e.contains("input_encoding") && e.contains("circular"),
        "{e}"
    );
}

#[test]
fn the_automatic_recipe_wraps_only_joints_that_turn_a_full_circle() {
    use bodyschema::schema::JointEncoding::{Linear, Periodic};
    use bodyschema::schema::fit::{MlpRecipe, wrapping_encoding};
    // The UR5's joints turn ±2π; the iCub arm's less than a turn.
    let model = bodyschema::kinematics::urdf::load_file(
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/urdf/ur5.urdf"
        )),
        "base_link",
        &["tool0"],
    )
    .unwrap();
    let name = model.chains[0].name.clone();
    let ur5 = bodyschema::kinematics::Chain::named(std::sync::Arc::new(model), &name).unwrap();
    let d = babble(
        &ur5,
        &BabbleParams {
            samples: 500,
            ..BabbleParams::default()
        },
    )
    .unwrap();
    assert_eq!(wrapping_encoding(&d), vec![Periodic; 6]);
    let r = MlpRecipe::automatic(&d);
    assert_eq!(r.hidden.len(), 4);
    assert!(r.hidden.iter().all(|&h| h >= 40));
    assert_eq!(wrapping_encoding(&small_data()), vec![Linear; 7]);
    assert_eq!(MlpRecipe::paper(&d).hidden, vec![48, 55]);
}

/// Inputs and targets in network units, spread over [−1, 1].
fn plain_samples(n: usize, n_in: usize, n_out: usize) -> bodyschema::schema::train::Samples {
    let u = (0..n * n_in).map(|i| ((i * 7919) % 101) as f64 / 50.0 - 1.0);
    let z = (0..n * n_out).map(|i| ((i * 104729) % 97) as f64 / 48.0 - 1.0);
    bodyschema::schema::train::Samples {
        u: u.collect(),
        z: z.collect(),
        n_in,
        n_out,
    }
}

#[test]
fn outputs_linear_in_the_weights_have_no_curvature() {
    // One linear layer: the outputs are linear in the weights, so f'' = 0 along any step, and
    // the geodesic acceleration built from it is zero.
    use bodyschema::schema::train::output_curvature;
    let s = plain_samples(700, 4, 3);
    let mut net = Network::new(&[4, 3], &[Activation::Linear], 3).unwrap();
    let theta = net.params();
    let step: Vec<f64> = (0..theta.len()).map(|i| 0.3 - 0.05 * i as f64).collect();
    let a = output_curvature(&mut net, &s, &step, 0.1).unwrap();
    assert_eq!(a.len(), 700 * 3);
    assert!(a.iter().all(|v| v.abs() < 1e-9), "{a:?}");
    assert_eq!(net.params(), theta);
}

#[test]
fn the_curvature_of_the_outputs_matches_a_fine_difference() {
    // For a tanh network, the width training uses (h = 0.1) agrees with a much finer one.
    use bodyschema::schema::train::output_curvature;
    let s = plain_samples(600, 3, 2);
    let mut net = Network::new(&[3, 6, 2], &[Activation::Tanh, Activation::Linear], 5).unwrap();
    let theta = net.params();
    let step: Vec<f64> = (0..theta.len())
        .map(|i| 0.02 * (i as f64 * 0.7).sin())
        .collect();
    let coarse = output_curvature(&mut net, &s, &step, 0.1).unwrap();
    let fine = output_curvature(&mut net, &s, &step, 1e-3).unwrap();
    assert_eq!(net.params(), theta);
    let norm = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>().sqrt();
    let diff: Vec<f64> = coarse.iter().zip(&fine).map(|(x, y)| x - y).collect();
    assert!(norm(&fine) > 1e-8, "{fine:?}");
    assert!(
        norm(&diff) < 1e-3 * norm(&fine),
        "{} vs {}",
        norm(&diff),
        norm(&fine)
    );
    // Bad sizes are refused, not read out of bounds.
    assert!(output_curvature(&mut net, &s, &step[1..], 0.1).is_err());
    assert!(output_curvature(&mut net, &s, &step, 0.0).is_err());
    assert!(output_curvature(&mut net, &plain_samples(10, 4, 2), &step, 0.1).is_err());
}

/// Every committed schema file reads with its training record typed, and the record writes
/// back as the same JSON: nothing a learner recorded is lost.
#[test]
fn every_shipped_training_record_is_typed_and_kept_whole() {
    use bodyschema::schema::file::SchemaFile;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas");
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("safetensors") {
            continue;
        }
        files += 1;
        let f = SchemaFile::read(&path).unwrap();
        let raw: serde_json::Value = serde_json::from_str(&f.metadata["training"]).unwrap();
        let typed = serde_json::to_value(&f.schema.meta.training).unwrap();
        assert_eq!(typed, raw, "{}", path.display());
        let t = &f.schema.meta.training;
        assert!(
            t.data_meta.is_some(),
            "{}: no data provenance",
            path.display()
        );
        assert!(t.command.is_some(), "{}: no command line", path.display());
    }
    assert!(files >= 6, "{files} schema files");
}
