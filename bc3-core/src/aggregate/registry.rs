//! Aggregation rules registered by name, so that a user's own rule can be named in a config
//! file, `--set` and a sweep like a built-in one (`agent.target_rule = "median"`).
//!
//! A binary registers its rules once, before it reads any config (`bc3_bench::Cli::with_rule`
//! does it for the command line); the registry is per process, so a sweep's cells and SLURM
//! tasks, which run the same binary, know the same rules. A name may take numeric parameters,
//! `name(0.5,2)`, which reach the rule's factory.

use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock, RwLock};

use super::Aggregate;

/// Builds a registered rule from the parameters its name was given (`median(2)` gives `[2.0]`);
/// `Err` says what is wrong with them.
pub type RuleFactory = Arc<dyn Fn(&[f64]) -> Result<Box<dyn Aggregate>, String> + Send + Sync>;

/// Names the config grammar gives to its own rules: a registered rule may not take one.
pub const BUILT_IN_NAMES: [&str; 9] = [
    "min",
    "mean",
    "max",
    "first",
    "redq",
    "subset-min",
    "trimmed-mean",
    "mean-std",
    "lerp",
];

fn registry() -> &'static RwLock<BTreeMap<String, RuleFactory>> {
    static REGISTRY: OnceLock<RwLock<BTreeMap<String, RuleFactory>>> = OnceLock::new();
    REGISTRY.get_or_init(|| RwLock::new(BTreeMap::new()))
}

/// Why a rule could not be registered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegisterError {
    /// The name is not a lowercase identifier (letters, digits, `-`, `_`, starting with a letter).
    #[error("rule name {0:?} is not a lowercase identifier (letters, digits, '-' or '_', starting with a letter)")]
    BadName(String),
    /// The name is one of the grammar's own.
    #[error("rule name {0:?} is a built-in rule's: choose another name")]
    BuiltIn(String),
    /// Another rule has the name.
    #[error("a rule named {0:?} is registered already")]
    Taken(String),
}

/// Registers `factory` under `name` for this process.
pub fn register_rule(name: &str, factory: RuleFactory) -> Result<(), RegisterError> {
    let well_formed = name.chars().next().is_some_and(|c| c.is_ascii_lowercase())
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_');
    if !well_formed {
        return Err(RegisterError::BadName(name.to_owned()));
    }
    if BUILT_IN_NAMES.contains(&name) {
        return Err(RegisterError::BuiltIn(name.to_owned()));
    }
    let mut rules = registry().write().unwrap_or_else(|e| e.into_inner());
    if rules.contains_key(name) {
        return Err(RegisterError::Taken(name.to_owned()));
    }
    rules.insert(name.to_owned(), factory);
    Ok(())
}

/// The factory registered under `name`, if any.
pub fn registered_rule(name: &str) -> Option<RuleFactory> {
    registry().read().unwrap_or_else(|e| e.into_inner()).get(name).cloned()
}

/// The names registered in this process, sorted.
pub fn registered_names() -> Vec<String> {
    registry()
        .read()
        .unwrap_or_else(|e| e.into_inner())
        .keys()
        .cloned()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregate::{AggregateCtx, AggregateRule};
    use burn::tensor::{Device, Tensor};

    /// `scale * max`: a parameterised rule for the tests.
    struct ScaledMax(f64);

    impl Aggregate for ScaledMax {
        fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
            q.max_dim(0).squeeze_dim::<1>(0) * self.0
        }
        fn name(&self) -> String {
            format!("scaled-max({})", self.0)
        }
    }

    fn scaled_max() -> RuleFactory {
        Arc::new(|p: &[f64]| match p {
            [s] => Ok(Box::new(ScaledMax(*s)) as Box<dyn Aggregate>),
            _ => Err("scaled-max takes one parameter".into()),
        })
    }

    #[test]
    fn a_registered_name_parses_with_its_parameters_and_computes_its_rule() {
        register_rule("scaled-max", scaled_max()).expect("registers");
        let rule: AggregateRule = "scaled-max(0.5)".parse().expect("parses once registered");
        assert_eq!(rule.to_string(), "scaled-max(0.5)", "round trip");
        rule.validate(3).expect("valid");
        let q = Tensor::<2>::from_floats([[1.0, -2.0], [4.0, 0.0]], &Device::flex());
        let v = rule
            .resolve()
            .expect("resolves")
            .aggregate(q, &mut AggregateCtx::new(0));
        assert_eq!(v.into_data().try_to_vec::<f32>().expect("f32"), vec![2.0, 0.0]);
        assert_eq!(crate::Aggregate::name(&rule), "scaled-max(0.5)", "the rule's own name");
        // The factory's refusal is the config's error.
        let bad: AggregateRule = "scaled-max"
            .parse()
            .expect("parses: parameters are checked by the factory");
        let err = bad.validate(3).expect_err("no parameter");
        assert!(err.contains("scaled-max takes one parameter"), "{err}");
        assert!(registered_names().contains(&"scaled-max".to_owned()));
    }

    #[test]
    fn bad_taken_and_built_in_names_are_refused_and_unknown_ones_name_the_registered() {
        let f = scaled_max();
        assert_eq!(
            register_rule("Median", f.clone()),
            Err(RegisterError::BadName("Median".into()))
        );
        assert_eq!(register_rule("9x", f.clone()), Err(RegisterError::BadName("9x".into())));
        assert_eq!(
            register_rule("mean", f.clone()),
            Err(RegisterError::BuiltIn("mean".into()))
        );
        register_rule("twice-registered", f.clone()).expect("first");
        assert_eq!(
            register_rule("twice-registered", f),
            Err(RegisterError::Taken("twice-registered".into()))
        );
        let err = "no-such-rule"
            .parse::<AggregateRule>()
            .expect_err("unknown")
            .to_string();
        assert!(
            err.contains("unknown rule 'no-such-rule'") && err.contains("twice-registered"),
            "{err}"
        );
    }
}
