//! Every CSV committed under `results/` has the columns bc3 writes today (a test only).

use std::fs;
use std::path::Path;

use bc3_agents::{BiasReport, PairValue};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::run_dir::RunDir;
use crate::sinks::files::{EpisodeRow, EvalRow};

/// The header bc3 writes today for rows of type `T`, from the first row of `path` read and
/// written back (columns the type lacks are dropped, columns the file lacks come back).
fn current_header<T: DeserializeOwned + Serialize>(path: &Path) -> std::result::Result<String, String> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| e.to_string())?;
    let row: T = match reader.deserialize().next() {
        Some(row) => row.map_err(|e| format!("its first row does not parse: {e}"))?,
        None => return Err("no rows".into()),
    };
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(row).map_err(|e| e.to_string())?;
    let text = String::from_utf8(w.into_inner().map_err(|e| e.to_string())?).map_err(|e| e.to_string())?;
    Ok(text.lines().next().unwrap_or_default().to_owned())
}

/// Every CSV under `results/` has the columns bc3 writes today, so that no column name
/// means two things across the committed files (`true_value_sem` did: the SEM over M x R
/// returns, later over M pairs). A file of an older schema is brought to the current one
/// by `scripts/rewrite_bias_csv.py` (which `scripts/collect_results.sh` runs).
#[test]
fn every_committed_csv_has_the_current_columns() {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../results");
    let mut stack = vec![results.clone()];
    let (mut checked, mut wrong) = (0, Vec::new());
    while let Some(dir) = stack.pop() {
        for entry in fs::read_dir(&dir).expect("results/ is readable") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
                continue;
            };
            if !name.ends_with(".csv") {
                continue;
            }
            let want = match name {
                RunDir::EVAL => current_header::<EvalRow>(&path),
                RunDir::EPISODES => current_header::<EpisodeRow>(&path),
                RunDir::BIAS => current_header::<BiasReport>(&path),
                RunDir::BIAS_PAIRS => current_header::<PairValue>(&path),
                "curves.csv" => Ok(crate::experiments::theory::CURVES_COLUMNS.join(",")),
                other => Err(format!("{other} is no known bc3 file: add its row type to this test")),
            };
            let text = fs::read_to_string(&path).expect("readable");
            let have = text.lines().next().unwrap_or_default();
            match want {
                Ok(want) if want == have => checked += 1,
                Ok(want) => wrong.push(format!(
                    "{}:\n  has     {have}\n  current {want}",
                    path.strip_prefix(&results).unwrap_or(&path).display()
                )),
                Err(e) => wrong.push(format!("{}: {e}", path.display())),
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "{} committed CSVs have other columns than bc3 writes (run scripts/rewrite_bias_csv.py results):\n{}",
        wrong.len(),
        wrong.join("\n")
    );
    assert!(checked >= 100, "only {checked} CSVs found under {}", results.display());
}

/// `member_std` has one meaning in every committed file: the sample std (ddof 1) over the
/// critics. Every run with bias files says so in its summary.json (`member_std_ddof = 1`, written
/// by bc3 since 2026-12-24 or by `scripts/rewrite_bias_csv.py` when it rescaled older files), and
/// where the numbers themselves can tell (K = 2 with the min as the own estimate: mean - min is
/// half the distance of the two critics, the ddof-1 std over sqrt 2) every pair agrees.
#[test]
fn every_committed_member_std_is_the_ddof_1_std() {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("../results");
    let (mut runs, mut pairs_checked, mut wrong) = (0, 0, Vec::new());
    for experiment in fs::read_dir(&results).expect("results/").flatten() {
        for run in fs::read_dir(experiment.path()).into_iter().flatten().flatten() {
            let dir = run.path();
            if !dir.join(RunDir::BIAS).is_file() {
                continue;
            }
            runs += 1;
            let summary: serde_json::Value = fs::read_to_string(dir.join("summary.json"))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or_default();
            if summary.get("member_std_ddof").and_then(|v| v.as_i64()) != Some(1) {
                wrong.push(format!(
                    "{}: summary.json does not say member_std_ddof = 1",
                    dir.display()
                ));
                continue;
            }
            let config = fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
            let min_of_two = config.contains("members = 2") && config.contains("target_rule = \"min\"");
            if !min_of_two {
                continue;
            }
            let mut reader = csv::Reader::from_path(dir.join(RunDir::BIAS_PAIRS)).expect("bias-pairs.csv");
            for row in reader.deserialize::<PairValue>() {
                let p = row.expect("a pair row");
                let want = (p.mean_estimate - p.estimate) * std::f64::consts::SQRT_2;
                if (want - p.member_std).abs() > 1e-6 * (1.0 + want.abs()) {
                    wrong.push(format!(
                        "{}: pair {} at step {}: member_std {} is not (mean - min) * sqrt 2 = {want}",
                        dir.display(),
                        p.index,
                        p.step,
                        p.member_std
                    ));
                    break;
                }
                pairs_checked += 1;
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    assert!(
        runs >= 40 && pairs_checked >= 1000,
        "{runs} runs, {pairs_checked} pairs"
    );
}
