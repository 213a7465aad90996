//! What `reach` prints: the results table, one reach in words, and the `--tool` flag.

use anyhow::{Context, bail};
use bodyschema::body::{Body, PointGoals, PointsReach, RigidTool, Sureness, Verdict};
use bodyschema::report::Csv;

/// Parses `--tool stick|rod[:MM]`.
pub(super) fn parse_tool(spec: &str) -> anyhow::Result<RigidTool> {
    let (kind, len) = match spec.split_once(':') {
        Some((k, l)) => (
            k,
            Some(
                l.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite() && *v > 0.0)
                    .with_context(|| format!("--tool {spec}: '{l}' is not a length in mm"))?,
            ),
        ),
        None => (spec, None),
    };
    Ok(match kind {
        "stick" => RigidTool::Stick {
            beyond_mm: len.unwrap_or(200.0),
        },
        "rod" => RigidTool::Rod {
            length_mm: len.unwrap_or(150.0),
        },
        other => bail!("--tool '{other}' is not stick or rod"),
    })
}

fn mm(x: [f64; 3]) -> [f64; 3] {
    x.map(|v| v * 1e3)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

pub(super) fn results_csv(body: &Body, goals: &PointGoals, results: &[PointsReach]) -> String {
    let points = goals.points();
    let mut header: Vec<String> = vec!["target".into()];
    for p in points {
        for ax in ["x", "y", "z"] {
            header.push(format!("{p}_target_{ax}_mm"));
        }
    }
    for j in body.joint_names() {
        header.push(format!("{j}_deg"));
    }
    for p in points {
        for ax in ["x", "y", "z"] {
            header.push(format!("{p}_reached_{ax}_mm"));
        }
    }
    for p in points {
        header.push(format!("{p}_true_error_mm"));
    }
    for h in ["residual_mm", "verdict", "steps", "restarts", "time_us"] {
        header.push(h.into());
    }
    // A schema with its posterior says how sure it is; the columns exist only then.
    let sure = body.posterior().is_some();
    if sure {
        for h in [
            "expected_error_1sigma_mm",
            "expected_error_p95_mm",
            "unsure",
        ] {
            header.push(h.into());
        }
    }
    let hs: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut csv = Csv::new(&hs);
    for (i, r) in results.iter().enumerate() {
        let targets = goals.targets_mm(i);
        let mut row = vec![i.to_string()];
        row.extend(targets.iter().flatten().map(|v| format!("{v:.4}")));
        row.extend(r.q.iter().map(|v| format!("{:.5}", v.to_degrees())));
        row.extend(
            r.points_m
                .iter()
                .flat_map(|x| mm(*x))
                .map(|v| format!("{v:.4}")),
        );
        for (t, x) in targets.iter().zip(&r.true_points_m) {
            row.push(format!("{:.4}", dist(mm(*x), *t)));
        }
        row.push(format!("{:.4}", r.residual_m * 1e3));
        row.push(
            if r.reached() {
                "reached"
            } else {
                "out_of_reach"
            }
            .into(),
        );
        row.push(r.steps.to_string());
        row.push(r.restarts.to_string());
        row.push(format!("{:.1}", r.time_s * 1e6));
        if sure {
            match &r.sureness {
                Some(e) => {
                    row.push(format!("{:.4}", e.sigma_mm));
                    row.push(format!("{:.4}", e.p95_mm));
                    row.push(e.unsure.to_string());
                }
                None => row.extend(["", "", ""].map(String::from)),
            }
        }
        csv.row(&row);
    }
    csv.finish()
}

pub(super) fn print_single(body: &Body, goals: &PointGoals, r: &PointsReach) -> anyhow::Result<()> {
    let learnt = body.schema().is_some();
    match r.verdict {
        Verdict::Reached => println!("reached (body model residual {:.4} mm)", r.residual_m * 1e3),
        Verdict::OutOfReach { residual_mm } => {
            println!("out of reach: the body's best is {residual_mm:.2} mm from the goal (model)")
        }
    }
    for (k, p) in goals.points().iter().enumerate() {
        let t = goals.targets_mm(0)[k];
        let (m, tr) = (mm(r.points_m[k]), mm(r.true_points_m[k]));
        println!(
            "  {p}: target ({:.2}, {:.2}, {:.2}) mm, {} ({:.2}, {:.2}, {:.2}){}",
            t[0],
            t[1],
            t[2],
            if learnt { "schema" } else { "reached" },
            m[0],
            m[1],
            m[2],
            if learnt {
                format!(
                    ", true ({:.2}, {:.2}, {:.2}): {:.3} mm from the target",
                    tr[0],
                    tr[1],
                    tr[2],
                    dist(tr, t)
                )
            } else {
                String::new()
            }
        );
    }
    if let Some(e) = &r.sureness {
        println!("  {}", sureness_line(e));
    }
    // Where the network extrapolates, its "reached" is not to be trusted: say so.
    for e in body.extrapolations(&r.q)? {
        let x = e.at_mm;
        println!(
            "  note: {} ends at ({:.0}, {:.0}, {:.0}) mm, outside the volume its schema was \
             learnt in ({:?} mm): the schema extrapolates there (reach --plan declines such goals)",
            e.point, x[0], x[1], x[2], e.box_mm
        );
    }
    println!("  final joints (deg):");
    for (j, v) in body.joint_names().iter().zip(&r.q) {
        println!("    {j:<18} {:9.3}", v.to_degrees());
    }
    println!(
        "  {} steps, {} imagined restarts, {:.1} µs",
        r.steps,
        r.restarts,
        r.time_s * 1e6
    );
    Ok(())
}

/// The schema's expected error at a reach's end, and whether it is unsure there, in one line.
pub(super) fn sureness_line(e: &Sureness) -> String {
    let figures = format!(
        "expected error at {}: {:.3} mm (1σ), {:.3} mm (95 %)",
        e.point, e.sigma_mm, e.p95_mm
    );
    match e.reason() {
        Some(why) => format!("UNSURE: {figures}; {why}"),
        None => format!(
            "{figures}: within the tolerance of {} mm",
            bodyschema::io::shown(e.tolerance_mm)
        ),
    }
}
