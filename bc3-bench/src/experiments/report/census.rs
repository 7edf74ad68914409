//! How many verdicts a page holds, and how many a 95% rule would give by chance: a page of
//! many claims at 95% each states some "agrees" or "disagrees" even if nothing were true.

/// The verdicts a page states, by kind.
#[derive(Debug, Default, PartialEq)]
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

    /// The page's paragraph: the counts and what chance alone would give.
    pub(super) fn paragraph(&self) -> String {
        let total = self.agrees + self.disagrees + self.undecided;
        format!(
            "This page states **{total} verdicts**: {} agree, {} disagree, {} decide nothing (too short to \
             tell, no detectable difference, no verdict, not measured). Each is a 95% rule, so if no claim \
             were true about {:.1} of the {total} would still read agrees or disagrees by chance alone \
             (5% each; fewer in fact, since the same cells feed several verdicts and the P(BC3 > X) \
             verdicts also need the rank test): read a single verdict with that in mind.\n\n",
            self.agrees,
            self.disagrees,
            self.undecided,
            0.05 * total as f64
        )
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
}
