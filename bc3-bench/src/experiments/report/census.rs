//! How many verdicts a page holds, and how many a 95% rule would give by chance: a page of
//! many claims at 95% each states some "agrees" or "disagrees" even if nothing were true.
//!
//! The experiments' verdicts are counted from the page's bold text; the finite-MDP theorems'
//! verdicts from their `verdicts.json` (their tables print outcomes in words a text count would
//! misread), "holds" as agrees and "fails" as disagrees.

use std::ops::{Add, AddAssign};
use std::path::Path;

use anyhow::{Context, Result, bail};

/// The verdicts a page states, by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Census {
    /// "agrees" (including "no progress ...: agrees" and "worse than untrained: agrees").
    pub(super) agrees: usize,
    /// "disagrees" (including "progress: disagrees").
    pub(super) disagrees: usize,
    /// Everything that decides nothing: too short to tell, no detectable difference, no
    /// verdict, needs more seeds, not measured.
    pub(super) undecided: usize,
}

/// Words a verdict of the page starts with (each is written bold, `**...**`).
const UNDECIDED: [&str; 5] = [
    "too short to tell",
    "no detectable difference",
    "no verdict",
    "needs >= 2 seeds",
    "not measured",
];

impl Census {
    /// Counts the bold verdicts of `page`.
    pub(super) fn of(page: &str) -> Self {
        let mut census = Self::default();
        // Bold spans are the odd pieces between `**` markers.
        for span in page.split("**").skip(1).step_by(2) {
            let decided = |word: &str| span.starts_with(word) || span.contains(&format!(": {word}"));
            if UNDECIDED.iter().any(|u| span.starts_with(u)) {
                census.undecided += 1;
            } else if decided("disagrees") {
                census.disagrees += 1;
            } else if decided("agrees") {
                census.agrees += 1;
            }
        }
        census
    }

    /// Counts the theorem verdicts of a theory run's `verdicts.json`: every comparison and every
    /// convergence outcome ("holds", "fails", anything else decides nothing).
    pub(super) fn of_theory(verdicts: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(verdicts).with_context(|| format!("reading {}", verdicts.display()))?;
        let json: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {} as JSON", verdicts.display()))?;
        let mut census = Self::default();
        for list in ["comparisons", "convergence"] {
            let Some(items) = json.get(list).and_then(|v| v.as_array()) else {
                bail!(
                    "{} has no '{list}' list: it is not a theory run's verdicts; rerun `bc3-bench theory`",
                    verdicts.display()
                );
            };
            for item in items {
                match item.get("outcome").and_then(|o| o.as_str()) {
                    Some("holds") => census.agrees += 1,
                    Some("fails") => census.disagrees += 1,
                    Some(_) => census.undecided += 1,
                    None => bail!(
                        "{}: an entry of '{list}' has no 'outcome': rerun `bc3-bench theory`",
                        verdicts.display()
                    ),
                }
            }
        }
        Ok(census)
    }

    /// The page's paragraph: the counts and what chance alone would give.
    pub(super) fn paragraph(&self) -> String {
        let total = self.agrees + self.disagrees + self.undecided;
        format!(
            "This page states **{total} verdicts**: {} agree, {} disagree, {} decide nothing (too short to \
             tell, no detectable difference, no verdict, not measured). Each is a 95% rule, so if no claim \
             were true about {:.1} of the {total} would still read agrees or disagrees by chance alone \
             (5% each; fewer in fact, since the same cells feed several verdicts and the P(BC3 > X) \
             verdicts also need the rank test): read a single verdict with that in mind. The finite-MDP \
             theorems' holds and fails count as agree and disagree.\n\n",
            self.agrees,
            self.disagrees,
            self.undecided,
            0.05 * total as f64
        )
    }
}

impl AddAssign for Census {
    fn add_assign(&mut self, other: Self) {
        self.agrees += other.agrees;
        self.disagrees += other.disagrees;
        self.undecided += other.undecided;
    }
}

impl Add for Census {
    type Output = Self;

    fn add(mut self, other: Self) -> Self {
        self += other;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_are_counted_by_kind() {
        let page = "- a → **agrees**\n- b → **disagrees**\n- c → **too short to tell (x)**\n\
                    - d: **progress: disagrees**\n- e: **no progress beyond ±10%: agrees**\n\
                    Code path: **gemm AVX-512**; **needs >= 2 seeds**";
        assert_eq!(
            Census::of(page),
            Census {
                agrees: 2,
                disagrees: 2,
                undecided: 2
            }
        );
        let p = Census::of(page).paragraph();
        assert!(
            p.contains("**6 verdicts**: 2 agree, 2 disagree, 2 decide nothing"),
            "{p}"
        );
        assert!(p.contains("about 0.3 of the 6"), "{p}");
    }

    #[test]
    fn theory_verdicts_are_counted_from_their_file_not_their_tables() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("verdicts.json");
        std::fs::write(
            &path,
            r#"{"comparisons": [{"outcome": "holds"}, {"outcome": "fails"}, {"outcome": "holds"},
                 {"outcome": "too-short-to-tell"}],
               "convergence": [{"outcome": "fails"}, {"outcome": "too-short-to-tell"}],
               "drift": []}"#,
        )
        .unwrap();
        let theory = Census::of_theory(&path).unwrap();
        assert_eq!(
            theory,
            Census {
                agrees: 2,
                disagrees: 2,
                undecided: 2
            }
        );
        let page = Census::of("- a → **agrees**\n| x | **too short to tell** |");
        assert_eq!(
            page + theory,
            Census {
                agrees: 3,
                disagrees: 2,
                undecided: 3
            }
        );
        std::fs::write(&path, "{}").unwrap();
        let err = format!("{:#}", Census::of_theory(&path).unwrap_err());
        assert!(err.contains("no 'comparisons' list"), "{err}");
        std::fs::write(&path, r#"{"comparisons": [{}], "convergence": []}"#).unwrap();
        let err = format!("{:#}", Census::of_theory(&path).unwrap_err());
        assert!(err.contains("has no 'outcome'"), "{err}");
    }
}
