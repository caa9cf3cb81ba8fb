//! `heli log mat`: the MATLAB file a student loads, read back by an independent reader
//! (`scipy.io.loadmat`), every value equal to the CSV export's.

mod common;

use std::process::Command;

use common::{heli, scratch, stderr};

/// The MAT variables and the CSV columns that hold the same values.
const PAIRS: [(&str, &str); 27] = [
    ("t", "time_s"),
    ("tick", "tick"),
    ("p", "p"),
    ("e", "e"),
    ("lambda", "lambda"),
    ("p_hat", "est_p"),
    ("p_dot", "est_p_dot"),
    ("e_hat", "est_e"),
    ("e_dot", "est_e_dot"),
    ("lambda_hat", "est_lambda"),
    ("lambda_dot", "est_lambda_dot"),
    ("p_true", "true_p"),
    ("p_dot_true", "true_p_dot"),
    ("e_true", "true_e"),
    ("e_dot_true", "true_e_dot"),
    ("lambda_true", "true_lambda"),
    ("lambda_dot_true", "true_lambda_dot"),
    ("p_ref", "ref_p"),
    ("e_dot_ref", "ref_e_dot"),
    ("lambda_dot_ref", "ref_lambda_dot"),
    ("gamma", "gamma"),
    ("zeta", "zeta"),
    ("V_s", "v_s"),
    ("V_d", "v_d"),
    ("V_f", "v_f"),
    ("V_b", "v_b"),
    ("state", "state"),
];

/// Loads the .mat with SciPy and compares every variable with its CSV column, exactly
/// (NaN equal to NaN). Prints "ok N" or what differs.
const CHECK: &str = r#"
import csv, math, sys
import scipy.io
mat = scipy.io.loadmat(sys.argv[1])
with open(sys.argv[2]) as f:
    rows = list(csv.DictReader(f))
pairs = [p.split("=") for p in sys.argv[3].split(",")]
for name, column in pairs:
    v = mat[name]
    if v.shape != (len(rows), 1):
        sys.exit(f"{name}: shape {v.shape}, {len(rows)} rows in the CSV")
    for i, row in enumerate(rows):
        a, b = float(v[i, 0]), float(row[column])
        if not (a == b or (math.isnan(a) and math.isnan(b))):
            sys.exit(f"{name}[{i}] = {a!r}, CSV {column} = {b!r}")
print("ok", len(rows))
"#;

fn scipy_is_there() -> bool {
    Command::new("python3")
        .args(["-c", "import scipy.io"])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn the_mat_file_reads_back_in_scipy_equal_to_the_csv() {
    if !scipy_is_there() {
        // `.ci/run` installs SciPy, so CI does not take this branch.
        eprintln!("skipped: python3 with scipy is not installed (pip install scipy)");
        return;
    }
    let dir = scratch("matlab");
    let log = dir.join("f.cbor");
    let mat = dir.join("f.mat");
    let csv = dir.join("f.csv");
    let out = heli(&[
        "sim",
        "--scenario",
        "report",
        "--duration",
        "3",
        "--log",
        log.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    for args in [
        [
            "log",
            "mat",
            log.to_str().unwrap(),
            "--out",
            mat.to_str().unwrap(),
        ],
        [
            "log",
            "csv",
            log.to_str().unwrap(),
            "--out",
            csv.to_str().unwrap(),
        ],
    ] {
        let out = heli(&args);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    }
    let pairs: Vec<String> = PAIRS.iter().map(|(m, c)| format!("{m}={c}")).collect();
    let check = Command::new("python3")
        .args(["-c", CHECK])
        .arg(&mat)
        .arg(&csv)
        .arg(pairs.join(","))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    assert_eq!(said.trim(), "ok 3000", "{said}");
}
