//! `heli design`: the lab's MATLAB part, printed.

use std::fmt::Write as _;
use std::path::PathBuf;

use heli_design::Complex;
use heli_gains::Gains;
use nalgebra::{DMatrix, Dim, Matrix, RawStorage};
use serde_json::{Value, json};

use heli_flight::Failure;

/// `heli design`'s arguments.
#[derive(Debug, clap::Args)]
pub struct DesignArgs {
    /// The configuration file (default: configs/sim.toml, built in).
    #[arg(long)]
    config: Option<PathBuf>,
    /// One JSON object instead of tables.
    #[arg(long)]
    json: bool,
}

/// Runs `heli design`.
pub fn run(args: &DesignArgs) -> Result<(), Failure> {
    let config = heli_flight::load_config(args.config.as_deref())?;
    let gains = heli_gains::design(&config).map_err(|e| Failure::config(&e))?;
    if args.json {
        let mut value = to_json(&gains);
        if let Some(estimator) = estimator_json(&config, &gains)? {
            value["estimator"] = estimator;
        }
        let text = serde_json::to_string_pretty(&value)
            .map_err(|e| Failure::internal(format!("cannot encode the design as JSON: {e}")))?;
        super::print(&format!("{text}\n"))?;
    } else {
        super::print(&to_text(&config.source, &gains))?;
    }
    Ok(())
}

/// A matrix as an array of rows.
/// The discrete estimator `[estimator] kind` names, as the loop runs it: its gain for the
/// state (6 x 3, columns `[p, e, lambda]`, unmeasured ones zero), the bias states' gain (rows
/// `[d_s, d_d, d_lambda]`) and the poles of the augmented error dynamics (z-plane). `None`
/// for the filtered derivative.
fn estimator_json(config: &heli_config::Config, gains: &Gains) -> Result<Option<Value>, Failure> {
    let (kind, g) = match config.file.estimator.kind {
        heli_config::EstimatorKind::Derivative => return Ok(None),
        heli_config::EstimatorKind::Luenberger => {
            ("luenberger", heli_gains::luenberger_discrete(config, gains))
        }
        heli_config::EstimatorKind::Kalman => {
            ("kalman", heli_gains::kalman_discrete(config, gains))
        }
        heli_config::EstimatorKind::Ekf => {
            // Time-varying: its gain is its covariance's, propagated in flight; what is fixed
            // before the loop starts is the noise it is propagated with.
            let k = &config.file.kalman;
            let measured: Vec<_> = ["p", "e", "lambda"]
                .into_iter()
                .zip(heli_gains::measured_mask(config))
                .filter_map(|(name, m)| m.then_some(name))
                .collect();
            let q: Vec<_> = k.q.iter().chain(&k.q_thrust).collect();
            return Ok(Some(json!({
                "kind": "ekf",
                "prediction": "nonlinear",
                "states": ["p", "p_dot", "e", "e_dot", "lambda", "lambda_dot", "delta_f", "delta_b"],
                "measured": measured,
                "q": q,
                "r": k.r,
                "thrust_variance_initial": k.thrust_variance_initial,
            })));
        }
    };
    let g = g.map_err(|e| Failure::config(&heli_config::ConfigErrors(vec![e])))?;
    Ok(Some(json!({
        "kind": kind,
        "prediction": match config.file.observer.prediction {
            heli_config::Prediction::Linear => "linear",
            heli_config::Prediction::Nonlinear => "nonlinear",
        },
        "disturbances": config.file.observer.disturbances.iter().map(|d| d.name()).collect::<Vec<_>>(),
        "l": rows(&g.l),
        "l_disturbance": rows(&g.ld),
        "poles_z": poles_json(&g.poles_z),
    })))
}

pub fn rows<R: Dim, C: Dim, S: RawStorage<f64, R, C>>(m: &Matrix<f64, R, C, S>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|r| Value::Array((0..m.ncols()).map(|c| json!(m[(r, c)])).collect()))
            .collect(),
    )
}

/// Poles as `[[re, im], ...]`.
pub fn poles_json(poles: &[Complex<f64>]) -> Value {
    Value::Array(poles.iter().map(|p| json!([p.re, p.im])).collect())
}

/// The design as the JSON object `heli design --json` prints.
pub fn to_json(g: &Gains) -> Value {
    let p = g.plant.params();
    let d = g.plant.derived();
    json!({
        "plant": {
            "k_f": p.k_f, "v_s_star": d.v_s_star, "j_p": d.j_p, "j_e": d.j_e, "j_lambda": d.j_lambda,
            "l1": d.l1, "l2": d.l2, "l3": d.l3, "l4": d.l4, "k1": d.k1, "k2": d.k2, "k3": d.k3,
        },
        "linear": { "a": rows(&g.linear.a), "b": rows(&g.linear.b) },
        "lqr": {
            "k": rows(&g.lqr.k), "p": rows(&g.lqr.p), "poles": poles_json(&g.lqr.poles),
            "ctrb_rank": g.lqr.ctrb_rank,
        },
        "lqr_i": {
            "k": rows(&g.lqr_i.k), "p": rows(&g.lqr_i.p), "poles": poles_json(&g.lqr_i.poles),
            "ctrb_rank": g.lqr_i.ctrb_rank,
        },
        "observer": {
            "measured": g.observer.measured.iter().map(|a| a.name()).collect::<Vec<_>>(),
            "disturbances": g.observer.disturbances.iter().map(|d| d.name()).collect::<Vec<_>>(),
            "l": rows(&g.observer.l), "poles": poles_json(&g.observer.poles),
            "obsv_rank": g.observer.obsv_rank,
        },
        "pd": { "k_pp": g.pd.k_pp, "k_pd": g.pd.k_pd, "poles": poles_json(&g.pd.poles) },
        "travel": { "k_rp": g.travel.k_rp, "pole": [g.travel.pole.re, g.travel.pole.im] },
    })
}

fn matrix_text<R: Dim, C: Dim, S: RawStorage<f64, R, C>>(
    out: &mut String,
    name: &str,
    m: &Matrix<f64, R, C, S>,
    row_names: &[&str],
    col_names: &[&str],
) {
    let _ = writeln!(out, "  {name} =");
    let width = 13;
    let _ = write!(out, "    {:>12}", "");
    for c in col_names {
        let _ = write!(out, "{c:>width$}");
    }
    let _ = writeln!(out);
    // Round-off from the solvers (1e-15 next to 45) reads as noise: show it as 0.
    let negligible = 1e-12 * m.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    for r in 0..m.nrows() {
        let _ = write!(out, "    {:>12}", row_names.get(r).copied().unwrap_or(""));
        for c in 0..m.ncols() {
            let v = m[(r, c)];
            let v = if v.abs() <= negligible { 0.0 } else { v };
            let _ = write!(out, "{:>width$}", format_number(v));
        }
        let _ = writeln!(out);
    }
}

fn format_number(v: f64) -> String {
    if v == 0.0 {
        "0".to_owned()
    } else if v.abs() >= 1e5 || v.abs() < 1e-3 {
        format!("{v:.4e}")
    } else {
        format!("{v:.6}")
    }
}

fn poles_text(poles: &[Complex<f64>]) -> String {
    poles
        .iter()
        .map(|p| {
            if p.im == 0.0 {
                format_number(p.re)
            } else {
                format!(
                    "{} {} {}j",
                    format_number(p.re),
                    if p.im < 0.0 { "-" } else { "+" },
                    format_number(p.im.abs())
                )
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

const X6: [&str; 6] = ["p", "p_dot", "e", "e_dot", "lambda", "lambda_dot"];
const U: [&str; 2] = ["V_s~", "V_d"];

/// The design as human-readable tables.
pub fn to_text(source: &str, g: &Gains) -> String {
    let mut out = String::new();
    let p = g.plant.params();
    let d = g.plant.derived();
    let _ = writeln!(out, "heli design of {source}\n");
    let _ = writeln!(out, "Plant");
    for (name, value, unit) in [
        ("K_f", p.k_f, "N/V"),
        ("V_s_star", d.v_s_star, "V"),
        ("J_p", d.j_p, "kg m^2"),
        ("J_e", d.j_e, "kg m^2"),
        ("J_lambda", d.j_lambda, "kg m^2"),
        ("L1", d.l1, "N m/V"),
        ("L2", d.l2, "N m"),
        ("L3", d.l3, "N m/V"),
        ("L4", d.l4, "N m/V"),
        ("K1", d.k1, "rad/s^2/V"),
        ("K2", d.k2, "rad/s^2/V"),
        ("K3", d.k3, "rad/s^2/rad"),
    ] {
        let _ = writeln!(out, "  {name:<10}{:>14}  {unit}", format_number(value));
    }
    let _ = writeln!(
        out,
        "\nLinear model about the equilibrium, x_dot = A x + B u"
    );
    matrix_text(&mut out, "A", &g.linear.a, &X6, &X6);
    matrix_text(&mut out, "B", &g.linear.b, &X6, &U);

    let x3 = ["p", "p_dot", "e_dot"];
    let x5 = ["p", "p_dot", "e_dot", "gamma", "zeta"];
    let r = ["p_c", "e_dot_c"];
    let _ = writeln!(
        out,
        "\nLQR on [p, p_dot, e_dot], u = P r - K x (controllability rank {} of 3)",
        g.lqr.ctrb_rank
    );
    matrix_text(&mut out, "K", &g.lqr.k, &U, &x3);
    matrix_text(&mut out, "P", &g.lqr.p, &U, &r);
    let _ = writeln!(out, "  poles: {}", poles_text(&g.lqr.poles));
    let _ = writeln!(
        out,
        "\nLQR with integral action on [p, p_dot, e_dot, gamma, zeta] (controllability rank {} of 5)",
        g.lqr_i.ctrb_rank
    );
    matrix_text(&mut out, "K", &g.lqr_i.k, &U, &x5);
    matrix_text(&mut out, "P (from its own K_x)", &g.lqr_i.p, &U, &r);
    let _ = writeln!(out, "  poles: {}", poles_text(&g.lqr_i.poles));

    let measured: Vec<_> = g.observer.measured.iter().map(|a| a.name()).collect();
    let biases: Vec<_> = g.observer.disturbances.iter().map(|d| d.name()).collect();
    let n = 6 + biases.len();
    let _ = writeln!(
        out,
        "\nLuenberger observer, y = [{}]{} (observability rank {} of {n})",
        measured.join(", "),
        if biases.is_empty() {
            String::new()
        } else {
            format!(", bias states [{}]", biases.join(", "))
        },
        g.observer.obsv_rank
    );
    let l: &DMatrix<f64> = &g.observer.l;
    let mut row_names: Vec<String> = X6.iter().map(|s| (*s).to_owned()).collect();
    row_names.extend(
        g.observer
            .disturbances
            .iter()
            .map(|d| format!("d_{}", d.name())),
    );
    let row_names: Vec<&str> = row_names.iter().map(String::as_str).collect();
    matrix_text(&mut out, "L", l, &row_names, &measured);
    let _ = writeln!(
        out,
        "  achieved eig(A - L C): {}",
        poles_text(&g.observer.poles)
    );

    let _ = writeln!(out, "\nPD pitch, V_d = K_pp (p_c - p) - K_pd p_dot");
    let _ = writeln!(
        out,
        "  K_pp = {}  K_pd = {}",
        format_number(g.pd.k_pp),
        format_number(g.pd.k_pd)
    );
    let _ = writeln!(out, "  poles: {}", poles_text(&g.pd.poles));
    let _ = writeln!(
        out,
        "\nTravel rate P, p_c = K_rp (lambda_dot_c - lambda_dot)"
    );
    let _ = writeln!(
        out,
        "  K_rp = {}  pole: {}",
        format_number(g.travel.k_rp),
        poles_text(&[g.travel.pole])
    );
    out
}
