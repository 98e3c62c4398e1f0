//! A paper's claims checked against a run (`claims.md`).
//!
//! Claims live in a small JSON file ([`SOFTCTRL`] is the SoftCTRL paper's; `bench report
//! --claims FILE` reads another): each says that some planners are lower (`least`) or higher
//! (`most`) on a per-scene metric than every other planner of a group. A claim is decided by the
//! paired comparisons it implies (each claimed planner against each other one, as in
//! [`crate::compare`]), Holm-corrected within the claim:
//! - **holds**: every comparison goes the claimed way at 5 %;
//! - **refuted**: some comparison goes the other way at 5 %;
//! - **inconclusive**: neither;
//! - **not run**: a planner it names is not in the run.

use rayon::prelude::*;
use serde::Deserialize;
use stats::paired::{holm, Paired};

use crate::compare::{pair, ALPHA, METRICS};
use harness::experiment::FinishedRun;

/// The SoftCTRL paper's claims.
pub const SOFTCTRL: &str = include_str!("../claims/softctrl.json");

/// A claims file.
#[derive(Clone, Debug, Deserialize)]
pub struct ClaimSet {
    /// The paper, as the heading names it.
    pub paper: String,
    /// Its claims.
    pub claims: Vec<Claim>,
}

/// Which way a claim goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// The planners are lower than the rest of the group.
    Least,
    /// The planners are higher than the rest of the group.
    Most,
}

/// One claim.
#[derive(Clone, Debug, Deserialize)]
pub struct Claim {
    /// Short id.
    pub id: String,
    /// The claim as the paper makes it.
    pub text: String,
    /// Lower or higher.
    pub kind: Direction,
    /// The per-scene metric (a key of [`METRICS`]).
    pub metric: String,
    /// The planners the claim is about.
    pub planners: Vec<String>,
    /// The group they are compared within (includes them).
    pub among: Vec<String>,
}

/// A claim's verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClaimVerdict {
    /// Every comparison goes the claimed way.
    Holds,
    /// Some comparison goes the other way.
    Refuted,
    /// Neither.
    Inconclusive,
    /// A planner it names did not run.
    NotRun,
}

impl ClaimVerdict {
    /// As `claims.md` writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            ClaimVerdict::Holds => "holds",
            ClaimVerdict::Refuted => "refuted",
            ClaimVerdict::Inconclusive => "inconclusive",
            ClaimVerdict::NotRun => "not run",
        }
    }
}

/// A claim with its comparisons and verdict.
#[derive(Clone, Debug)]
pub struct Checked {
    /// The claim.
    pub claim: Claim,
    /// (planner, other, paired result of planner − other, Holm-adjusted p) per comparison.
    pub tests: Vec<(String, String, Paired, f64)>,
    /// The verdict.
    pub verdict: ClaimVerdict,
}

/// What is wrong in a claims file.
#[derive(Debug, thiserror::Error)]
pub enum ClaimsError {
    /// It is not a claims file's JSON.
    #[error("claims file: {0}")]
    Json(#[from] serde_json::Error),
    /// A claim names a metric the comparison does not have.
    #[error("claim `{claim}`: unknown metric `{metric}` (known: {known:?})")]
    UnknownMetric {
        /// The claim's id.
        claim: String,
        /// The metric it names.
        metric: String,
        /// The metrics there are.
        known: Vec<&'static str>,
    },
    /// A claim's `planners` are empty or not all inside its `among`, or `among` has one planner.
    #[error("claim `{claim}`: `planners` must be non-empty and inside `among` (of two or more)")]
    BadPlanners {
        /// The claim's id.
        claim: String,
    },
}

/// Reads a claims file's text.
pub fn parse(text: &str) -> Result<ClaimSet, ClaimsError> {
    let set: ClaimSet = serde_json::from_str(text)?;
    for c in &set.claims {
        if !METRICS.iter().any(|m| m.key == c.metric) {
            let known = METRICS.iter().map(|m| m.key).collect();
            return Err(ClaimsError::UnknownMetric { claim: c.id.clone(), metric: c.metric.clone(), known });
        }
        if c.planners.is_empty() || c.planners.iter().any(|p| !c.among.contains(p)) || c.among.len() < 2 {
            return Err(ClaimsError::BadPlanners { claim: c.id.clone() });
        }
    }
    Ok(set)
}

/// Decides a claim from its paired comparisons and their Holm-adjusted p-values.
pub fn decide(kind: Direction, tests: &[(Paired, f64)]) -> ClaimVerdict {
    let claimed = |p: &Paired| match kind {
        Direction::Least => p.mean_diff < 0.0,
        Direction::Most => p.mean_diff > 0.0,
    };
    let significant = |q: f64| q < ALPHA;
    if tests.iter().any(|(p, q)| significant(*q) && !claimed(p) && p.mean_diff != 0.0) {
        ClaimVerdict::Refuted
    } else if tests.iter().all(|(p, q)| significant(*q) && claimed(p)) {
        ClaimVerdict::Holds
    } else {
        ClaimVerdict::Inconclusive
    }
}

/// Checks every claim of `set` on `run` (claims in parallel; the results do not depend on it).
pub fn check(run: &FinishedRun, set: &ClaimSet) -> Vec<Checked> {
    set.claims
        .par_iter()
        .map(|claim| {
            let ran = |p: &String| run.planners.contains(p);
            if !claim.among.iter().all(ran) {
                return Checked { claim: claim.clone(), tests: vec![], verdict: ClaimVerdict::NotRun };
            }
            let wanted: Vec<(&String, &String)> = claim
                .planners
                .iter()
                .flat_map(|a| claim.among.iter().filter(|b| !claim.planners.contains(b)).map(move |b| (a, b)))
                .collect();
            let pairs: Vec<(String, String, Paired)> = wanted
                .par_iter()
                .filter_map(|(a, b)| pair(run, a, b, &claim.metric).map(|p| ((*a).clone(), (*b).clone(), p)))
                .collect();
            let adjusted = holm(&pairs.iter().map(|t| t.2.p_value).collect::<Vec<_>>());
            let tests: Vec<(String, String, Paired, f64)> =
                pairs.into_iter().zip(adjusted).map(|((a, b, p), q)| (a, b, p, q)).collect();
            let verdict = if tests.is_empty() {
                ClaimVerdict::NotRun
            } else {
                decide(claim.kind, &tests.iter().map(|t| (t.2.clone(), t.3)).collect::<Vec<_>>())
            };
            Checked { claim: claim.clone(), tests, verdict }
        })
        .collect()
}

/// `claims.md`: one row per claim with its test, verdict and evidence.
pub fn markdown(set: &ClaimSet, checked: &[Checked], scenes: usize, seeds: usize) -> String {
    let mut out = format!(
        "**The claims of {} checked on this run ({scenes} scenes, {seeds} seed{}).** Each claim is decided by \
         paired comparisons by (seed, scene), Holm-corrected within the claim: it holds when every comparison goes \
         the claimed way at 5 %, is refuted when one goes the other way at 5 %, and is inconclusive otherwise. \
         Evidence: the mean difference (counts per {scenes} scenes, means per scene) with its 95 % bootstrap \
         interval and the adjusted p-value.\n\n| Claim | Test | Verdict | Evidence |\n|:--|:--|:--|:--|\n",
        set.paper,
        if seeds == 1 { "" } else { "s" }
    );
    for c in checked {
        let metric = METRICS.iter().find(|m| m.key == c.claim.metric).expect("checked by parse");
        let scale = if metric.per_set { scenes as f64 } else { 1.0 };
        let others: Vec<&String> = c.claim.among.iter().filter(|b| !c.claim.planners.contains(b)).collect();
        let test = format!(
            "{} {} than {} in {}",
            c.claim.planners.join(", "),
            match c.claim.kind {
                Direction::Least => "lower",
                Direction::Most => "higher",
            },
            others.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", "),
            metric.header
        );
        let evidence: Vec<String> = c
            .tests
            .iter()
            .map(|(a, b, p, q)| {
                let interval =
                    p.interval.map(|i| format!(" [{:.2}, {:.2}]", i.lo * scale, i.hi * scale)).unwrap_or_default();
                format!("{a} − {b}: {:.2}{interval}, p {}", p.mean_diff * scale, crate::compare::p_text(*q))
            })
            .collect();
        out.push_str(&format!(
            "| {} | {} | **{}** | {} |\n",
            c.claim.text.replace('|', "\\|"),
            test,
            c.verdict.as_str(),
            if evidence.is_empty() { "–".to_string() } else { evidence.join("; ") }
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paired(mean_diff: f64) -> Paired {
        Paired {
            mean_diff,
            interval: None,
            p_value: 0.0,
            prob_improvement: 0.5,
            prob_improvement_interval: None,
            per_seed: vec![],
        }
    }

    #[test]
    fn verdicts_both_ways() {
        let least = Direction::Least;
        assert_eq!(decide(least, &[(paired(-1.0), 0.01), (paired(-2.0), 0.02)]), ClaimVerdict::Holds);
        assert_eq!(decide(least, &[(paired(-1.0), 0.01), (paired(-2.0), 0.2)]), ClaimVerdict::Inconclusive);
        assert_eq!(decide(least, &[(paired(-1.0), 0.01), (paired(2.0), 0.01)]), ClaimVerdict::Refuted);
        assert_eq!(decide(Direction::Most, &[(paired(-1.0), 0.01)]), ClaimVerdict::Refuted);
        assert_eq!(decide(Direction::Most, &[(paired(1.0), 0.01)]), ClaimVerdict::Holds);
    }

    #[test]
    fn the_paper_claims_parse_and_bad_ones_are_named() {
        let set = parse(SOFTCTRL).unwrap();
        assert_eq!(set.claims.len(), 6);
        let bad = SOFTCTRL.replacen("\"metric\": \"failure\"", "\"metric\": \"speed\"", 1);
        let err = parse(&bad).unwrap_err();
        assert!(
            matches!(&err, ClaimsError::UnknownMetric { claim, metric, .. }
                if claim == "imkl-fewest-failures" && metric == "speed"),
            "{err}"
        );
        assert!(err.to_string().contains("imkl-fewest-failures"), "{err}");
    }
}
