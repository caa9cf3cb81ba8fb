//! Range checks that one key or section can tell, collected rather than stopping at the first.

use crate::{ConfigFile, PoleSpec, plant_of};

type Problems = Vec<(String, String)>;

pub(crate) fn check(file: &ConfigFile) -> Problems {
    let mut problems = Problems::new();
    if let Err(problem) = plant_of(&file.plant) {
        problems.push(problem);
    }
    weights(&mut problems, "lqr.q", &file.lqr.q, false);
    weights(&mut problems, "lqr.r", &file.lqr.r, true);
    weights(&mut problems, "lqr_i.q", &file.lqr_i.q, false);
    weights(&mut problems, "lqr_i.r", &file.lqr_i.r, true);
    observer(&mut problems, file);
    for (key, value) in [("pd.k_pp", file.pd.k_pp), ("pd.k_pd", file.pd.k_pd)] {
        if let Some(v) = value
            && !(v.is_finite() && v > 0.0)
        {
            problems.push((key.to_owned(), format!("must be a positive gain, got {v}")));
        }
    }
    if !(file.travel.k_rp.is_finite() && file.travel.k_rp < 0.0) {
        problems.push((
            "travel.k_rp".to_owned(),
            format!(
                "must be negative (K3 < 0: positive pitch drives travel negative), got {}",
                file.travel.k_rp
            ),
        ));
    }
    problems
}

fn weights(problems: &mut Problems, key: &str, values: &[f64], strictly_positive: bool) {
    for (i, &v) in values.iter().enumerate() {
        let ok = v.is_finite() && if strictly_positive { v > 0.0 } else { v >= 0.0 };
        if !ok {
            let expected = if strictly_positive {
                "positive"
            } else {
                "non-negative"
            };
            problems.push((
                key.to_owned(),
                format!("entry {i} must be a {expected} number (a diagonal weight), got {v}"),
            ));
        }
    }
}

fn observer(problems: &mut Problems, file: &ConfigFile) {
    let section = &file.observer;
    if section.measured.is_empty() {
        problems.push((
            "observer.measured".to_owned(),
            "must name at least one of \"p\", \"e\", \"lambda\"".to_owned(),
        ));
    }
    for (i, a) in section.measured.iter().enumerate() {
        if section.measured[..i].contains(a) {
            problems.push((
                "observer.measured".to_owned(),
                format!("\"{}\" is listed twice", a.name()),
            ));
        }
    }
    poles(problems, "observer.poles", &section.poles, 6);
}

/// Checks a pole list: finite, in the open left half plane, pairs with `im > 0`, and `n`
/// eigenvalues in all.
pub(crate) fn poles(problems: &mut Problems, key: &str, poles: &[PoleSpec], n: usize) {
    let count: usize = poles.iter().map(PoleSpec::count).sum();
    if count != n {
        problems.push((
            key.to_owned(),
            format!("must give {n} poles (a [re, im] pair counts as two), got {count}"),
        ));
    }
    for (i, pole) in poles.iter().enumerate() {
        let (re, im) = match *pole {
            PoleSpec::Real(re) => (re, 0.0),
            PoleSpec::Pair([re, im]) => (re, im),
        };
        if !(re.is_finite() && im.is_finite()) {
            problems.push((key.to_owned(), format!("entry {i} is not a finite number")));
        } else if re >= 0.0 {
            problems.push((
                key.to_owned(),
                format!("entry {i} has real part {re} rad/s: observer poles must be in the open left half plane"),
            ));
        } else if matches!(pole, PoleSpec::Pair(_)) && im <= 0.0 {
            problems.push((
                key.to_owned(),
                format!("entry {i}: a pair [re, im] stands for re +- j im and needs im > 0, got {im}; write a real pole as a number"),
            ));
        }
    }
}
