//! How K critic estimates become one value: the [`Aggregate`] trait, the built-in rules and a
//! config-string grammar for them.
//!
//! A rule of your own is a struct implementing [`Aggregate`]; it plugs into an agent builder
//! without touching bc3-core or the trainer:
//!
//! ```
//! use bc3_core::aggregate::{Aggregate, AggregateCtx};
//! use burn::tensor::{Device, Tensor};
//!
//! /// Mean of the two lowest estimates (a softer pessimism than min).
//! struct MeanOfTwoLowest;
//!
//! impl Aggregate for MeanOfTwoLowest {
//!     fn aggregate(&self, q: Tensor<2>, _ctx: &mut AggregateCtx) -> Tensor<1> {
//!         q.sort(0).narrow(0, 0, 2).mean_dim(0).squeeze_dim::<1>(0)
//!     }
//!     fn name(&self) -> String {
//!         "mean-of-two-lowest".into()
//!     }
//! }
//!
//! let device = Device::flex();
//! let q = Tensor::<2>::from_floats([[1.0, 5.0], [3.0, 2.0], [2.0, 9.0]], &device);
//! let v = MeanOfTwoLowest.aggregate(q, &mut AggregateCtx::new(0));
//! assert_eq!(v.into_data().try_to_vec::<f32>().unwrap(), vec![1.5, 3.5]);
//! ```

pub mod registry;

use std::fmt;
use std::str::FromStr;

use burn::tensor::{Int, Tensor, TensorData};
use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Per-update state a rule may use: the RNG of randomised rules (REDQ's subsets).
#[derive(Debug, Clone)]
pub struct AggregateCtx {
    /// Dedicated stream, so that adding a randomised rule changes no other stream.
    pub rng: ChaCha8Rng,
}

impl AggregateCtx {
    /// A context whose RNG starts from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

/// Reduces K member estimates to one value per sample.
pub trait Aggregate: Send + Sync {
    /// `q: [K, N] -> [N]`.
    fn aggregate(&self, q: Tensor<2>, ctx: &mut AggregateCtx) -> Tensor<1>;

    /// A name for logs and configs.
    fn name(&self) -> String;

    /// How many leading members (`0..m` of `k`) the rule reads. Where it is fewer than `k`
    /// (TD3's actor objective reads Q_1 alone), the actor step evaluates only those and passes
    /// `aggregate` a `[m, N]` tensor. The default, `k`, is right for every rule; a smaller
    /// answer must give the same values on the leading rows.
    fn members_read(&self, k: usize) -> usize {
        k
    }
}

/// The built-in rules, parseable from config strings (see [`GRAMMAR`]).
#[derive(Debug, Clone, PartialEq)]
pub enum AggregateRule {
    /// Minimum over members (SAC, TD3 clipped double Q).
    Min,
    /// Mean over members (BC3).
    Mean,
    /// Maximum over members.
    Max,
    /// Member 0 only (TD3's actor objective uses Q_1).
    First,
    /// Minimum over a fresh random subset of `m` members per call (REDQ).
    SubsetMin {
        /// Subset size, `1 <= m <= K`.
        m: usize,
    },
    /// Mean after dropping the `drop_low` lowest and `drop_high` highest members.
    TrimmedMean {
        /// Lowest estimates dropped.
        drop_low: usize,
        /// Highest estimates dropped.
        drop_high: usize,
    },
    /// `mean - beta * std` over members (population std).
    MeanMinusStd {
        /// Pessimism coefficient.
        beta: f64,
    },
    /// `(1 - lambda) * a + lambda * b`.
    Lerp(Box<AggregateRule>, Box<AggregateRule>, f64),
    /// A rule registered by name in this process ([`registry`]), with the numeric
    /// parameters its name was given.
    Registered {
        /// The registered name.
        name: String,
        /// `name(p1,p2)`'s parameters (empty for a bare name).
        params: Vec<f64>,
    },
}

/// The config-string grammar, quoted in parse errors.
pub const GRAMMAR: &str = "rule := min | mean | max | first | redq(M) | trimmed-mean(LOW,HIGH) | mean-std(BETA) \
                           | lerp(RULE,RULE,LAMBDA) | NAME | NAME(X,...) for a rule this binary registers; \
                           e.g. \"mean\", \"redq(2)\", \"lerp(min,mean,0.25)\"";

/// A config string that is not a rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid aggregation rule '{input}': {reason}. Grammar: {GRAMMAR}")]
pub struct ParseRuleError {
    /// The string given.
    pub input: String,
    /// What was wrong.
    pub reason: String,
}

fn members_of(q: &Tensor<2>) -> usize {
    q.dims()[0]
}

impl AggregateRule {
    /// Checks the rule against an ensemble of `k` members (subset and trim sizes).
    pub fn validate(&self, k: usize) -> Result<(), String> {
        match self {
            Self::SubsetMin { m } if *m == 0 || *m > k => Err(format!("redq({m}) needs 1 <= M <= K = {k}")),
            Self::TrimmedMean { drop_low, drop_high } if drop_low + drop_high >= k => Err(format!(
                "trimmed-mean({drop_low},{drop_high}) drops all K = {k} members"
            )),
            Self::Lerp(a, b, _) => a.validate(k).and(b.validate(k)),
            Self::Registered { .. } => self.registered().map(|_| ()),
            _ => Ok(()),
        }
    }

    /// Whether the rule's values depend on its inputs alone (never on `AggregateCtx`'s stream),
    /// so that one call over many independent problems' columns gives each problem what its
    /// own call would. False for REDQ's subsets and for registered rules, which may draw.
    pub fn is_deterministic(&self) -> bool {
        match self {
            Self::Min | Self::Mean | Self::Max | Self::First => true,
            Self::TrimmedMean { .. } | Self::MeanMinusStd { .. } => true,
            Self::Lerp(a, b, _) => a.is_deterministic() && b.is_deterministic(),
            Self::SubsetMin { .. } | Self::Registered { .. } => false,
        }
    }

    /// A registered rule built by its factory from its parameters; `Err` names the rule and
    /// what is wrong (not registered in this binary, bad parameters).
    fn registered(&self) -> Result<Box<dyn Aggregate>, String> {
        let Self::Registered { name, params } = self else {
            return Err(format!("{self} is a built-in rule"));
        };
        let factory = registry::registered_rule(name).ok_or_else(|| {
            format!(
                "rule '{name}' is not registered in this binary (registered: {})",
                names_or_none()
            )
        })?;
        factory(params).map_err(|e| format!("rule '{self}': {e}"))
    }
}

/// The registered rules' names for messages, or "none".
fn names_or_none() -> String {
    let names = registry::registered_names();
    if names.is_empty() {
        "none; a binary registers its own rules, see bc3_bench::Cli::with_rule".into()
    } else {
        names.join(", ")
    }
}

impl Aggregate for AggregateRule {
    fn aggregate(&self, q: Tensor<2>, ctx: &mut AggregateCtx) -> Tensor<1> {
        let k = members_of(&q);
        match self {
            Self::Min => q.min_dim(0).squeeze_dim(0),
            Self::Mean => q.mean_dim(0).squeeze_dim(0),
            Self::Max => q.max_dim(0).squeeze_dim(0),
            Self::First => q.narrow(0, 0, 1).squeeze_dim(0),
            Self::SubsetMin { m } => {
                let idx: Vec<i64> = sample(&mut ctx.rng, k, *m).into_iter().map(|i| i as i64).collect();
                let device = q.device();
                let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [*m]), &device);
                q.select(0, idx).min_dim(0).squeeze_dim(0)
            }
            Self::TrimmedMean { drop_low, drop_high } => q
                .sort(0)
                .narrow(0, *drop_low, k - drop_low - drop_high)
                .mean_dim(0)
                .squeeze_dim(0),
            Self::MeanMinusStd { beta } => {
                let (var, mean) = q.var_mean_bias(0);
                (mean - var.sqrt() * *beta).squeeze_dim(0)
            }
            Self::Lerp(a, b, lambda) => {
                let va = a.aggregate(q.clone(), ctx);
                let vb = b.aggregate(q, ctx);
                va * (1.0 - lambda) + vb * *lambda
            }
            // Configs are validated before an agent is built, so the rule exists here; the
            // agent builder resolves a top-level registered rule once (see `resolve`).
            Self::Registered { .. } => match self.registered() {
                Ok(rule) => rule.aggregate(q, ctx),
                Err(e) => panic!("{e}"),
            },
        }
    }

    fn name(&self) -> String {
        match self {
            Self::Registered { .. } => self.registered().map_or_else(|_| self.to_string(), |r| r.name()),
            _ => self.to_string(),
        }
    }

    fn members_read(&self, k: usize) -> usize {
        match self {
            Self::First => 1.min(k),
            Self::Lerp(a, b, _) => a.members_read(k).max(b.members_read(k)),
            Self::Registered { .. } => self.registered().map_or(k, |r| r.members_read(k)),
            _ => k,
        }
    }
}

impl AggregateRule {
    /// The rule as the agent runs it: a built-in rule itself, a registered one built once by
    /// its factory. `Err` names the rule and what is wrong.
    pub fn resolve(&self) -> Result<Box<dyn Aggregate>, String> {
        match self {
            Self::Registered { .. } => self.registered(),
            _ => Ok(Box::new(self.clone())),
        }
    }
}

impl fmt::Display for AggregateRule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Min => write!(f, "min"),
            Self::Mean => write!(f, "mean"),
            Self::Max => write!(f, "max"),
            Self::First => write!(f, "first"),
            Self::SubsetMin { m } => write!(f, "redq({m})"),
            Self::TrimmedMean { drop_low, drop_high } => write!(f, "trimmed-mean({drop_low},{drop_high})"),
            Self::MeanMinusStd { beta } => write!(f, "mean-std({beta})"),
            Self::Lerp(a, b, l) => write!(f, "lerp({a},{b},{l})"),
            Self::Registered { name, params } if params.is_empty() => write!(f, "{name}"),
            Self::Registered { name, params } => {
                let params: Vec<String> = params.iter().map(f64::to_string).collect();
                write!(f, "{name}({})", params.join(","))
            }
        }
    }
}

/// Splits `s` at top-level commas (commas inside parentheses stay).
fn split_args(s: &str) -> Vec<&str> {
    let (mut depth, mut start, mut out) = (0i32, 0, Vec::new());
    for (i, c) in s.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => depth -= 1,
            ',' if depth == 0 => {
                out.push(s[start..i].trim());
                start = i + 1;
            }
            _ => {}
        }
    }
    out.push(s[start..].trim());
    out
}

impl FromStr for AggregateRule {
    type Err = ParseRuleError;

    fn from_str(input: &str) -> Result<Self, Self::Err> {
        let err = |reason: String| ParseRuleError {
            input: input.to_owned(),
            reason,
        };
        let s = input.trim().to_ascii_lowercase();
        let (head, args) = match s.find('(') {
            Some(open) => {
                let Some(inner) = s[open + 1..].strip_suffix(')') else {
                    return Err(err("missing closing ')'".into()));
                };
                (s[..open].trim().to_owned(), Some(split_args(inner)))
            }
            None => (s.clone(), None),
        };
        let nargs = |n: usize| -> Result<Vec<&str>, ParseRuleError> {
            match &args {
                Some(a) if a.len() == n => Ok(a.clone()),
                _ => Err(err(format!("'{head}' takes {n} argument(s)"))),
            }
        };
        let int = |v: &str| {
            v.parse::<usize>()
                .map_err(|_| err(format!("'{v}' is not a whole number")))
        };
        let real = |v: &str| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(format!("'{v}' is not a number")))
        };
        let rule = match (head.as_str(), &args) {
            ("min", None) => Self::Min,
            ("mean", None) => Self::Mean,
            ("max", None) => Self::Max,
            ("first", None) => Self::First,
            ("redq" | "subset-min", _) => Self::SubsetMin { m: int(nargs(1)?[0])? },
            ("trimmed-mean", _) => {
                let a = nargs(2)?;
                Self::TrimmedMean {
                    drop_low: int(a[0])?,
                    drop_high: int(a[1])?,
                }
            }
            ("mean-std", _) => Self::MeanMinusStd {
                beta: real(nargs(1)?[0])?,
            },
            ("lerp", _) => {
                let a = nargs(3)?;
                let lambda = real(a[2])?;
                if !(0.0..=1.0).contains(&lambda) {
                    return Err(err(format!("lambda {lambda} is outside [0, 1]")));
                }
                Self::Lerp(Box::new(a[0].parse()?), Box::new(a[1].parse()?), lambda)
            }
            ("min" | "mean" | "max" | "first", Some(_)) => return Err(err(format!("'{head}' takes no arguments"))),
            _ if registry::registered_rule(&head).is_some() => Self::Registered {
                params: match &args {
                    Some(a) => a.iter().map(|v| real(v)).collect::<Result<_, _>>()?,
                    None => Vec::new(),
                },
                name: head.clone(),
            },
            _ => {
                return Err(err(format!(
                    "unknown rule '{head}' (registered in this binary: {})",
                    names_or_none()
                )));
            }
        };
        if let Self::SubsetMin { m: 0 } = rule {
            return Err(err("redq needs M >= 1".into()));
        }
        Ok(rule)
    }
}

impl Serialize for AggregateRule {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for AggregateRule {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    fn eval(rule: &str, q: [[f32; 3]; 4]) -> Vec<f32> {
        let device = Device::flex();
        let rule: AggregateRule = rule.parse().unwrap();
        rule.validate(4).unwrap();
        let q = Tensor::<2>::from_floats(q, &device);
        rule.aggregate(q, &mut AggregateCtx::new(0))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    }

    const Q: [[f32; 3]; 4] = [[1.0, 4.0, -2.0], [3.0, 0.0, -1.0], [2.0, 8.0, -4.0], [6.0, 4.0, 3.0]];

    fn approx(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    #[test]
    fn built_in_rules_compute_what_they_say() {
        assert_eq!(eval("min", Q), vec![1.0, 0.0, -4.0]);
        assert_eq!(eval("max", Q), vec![6.0, 8.0, 3.0]);
        assert_eq!(eval("first", Q), vec![1.0, 4.0, -2.0]);
        assert!(approx(&eval("mean", Q), &[3.0, 4.0, -1.0]));
        // drop lowest 1 and highest 1 of 4: mean of the middle two.
        assert!(approx(&eval("trimmed-mean(1,1)", Q), &[2.5, 4.0, -1.5]));
        // population std of column 0: values 1,3,2,6 -> mean 3, var (4+0+1+9)/4 = 3.5.
        let v = eval("mean-std(0.5)", Q);
        assert!((v[0] - (3.0 - 0.5 * 3.5f32.sqrt())).abs() < 1e-5, "{v:?}");
        assert!(approx(&eval("lerp(min,mean,0.25)", Q), &[1.5, 1.0, -3.25]));
        // redq(4) over 4 members is the min; redq(1) picks one member for every sample.
        assert_eq!(eval("redq(4)", Q), vec![1.0, 0.0, -4.0]);
        let one = eval("redq(1)", Q);
        assert!(Q.iter().any(|row| approx(row, &one)), "{one:?} is not one member's row");
    }

    #[test]
    fn deterministic_rules_ignore_the_context_and_the_others_say_so() {
        let device = Device::flex();
        let q = Tensor::<2>::from_floats(Q, &device);
        let run = |rule: &AggregateRule, seed: u64| {
            (0..8)
                .map(|_| {
                    rule.aggregate(q.clone(), &mut AggregateCtx::new(seed))
                        .into_data()
                        .try_to_vec::<f32>()
                        .unwrap()
                })
                .collect::<Vec<_>>()
        };
        for s in [
            "min",
            "mean",
            "max",
            "first",
            "trimmed-mean(1,1)",
            "mean-std(0.5)",
            "lerp(min,mean,0.25)",
        ] {
            let rule: AggregateRule = s.parse().unwrap();
            assert!(rule.is_deterministic(), "{s}");
            assert_eq!(run(&rule, 1), run(&rule, 2), "{s} reads the context");
        }
        for s in ["redq(2)", "lerp(min,redq(2),0.5)"] {
            let rule: AggregateRule = s.parse().unwrap();
            assert!(!rule.is_deterministic(), "{s}");
            assert_ne!(
                (1..40).map(|seed| run(&rule, seed)).collect::<Vec<_>>(),
                vec![run(&rule, 1); 39],
                "{s} draws from the context"
            );
        }
        let registered = AggregateRule::Registered {
            name: "user-rule".into(),
            params: vec![],
        };
        assert!(!registered.is_deterministic(), "a user's rule may draw");
    }

    #[test]
    fn redq_subsets_are_random_and_cover_members() {
        let device = Device::flex();
        let q = Tensor::<2>::from_floats([[0.0], [1.0], [2.0], [3.0], [4.0]], &device);
        let rule = AggregateRule::SubsetMin { m: 2 };
        let mut ctx = AggregateCtx::new(3);
        let mut seen = [0usize; 5];
        for _ in 0..400 {
            let v = rule
                .aggregate(q.clone(), &mut ctx)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()[0];
            seen[v as usize] += 1;
        }
        // min of a uniform 2-subset of {0..4} is i with probability (4 - i) / 10.
        for (i, n) in seen.iter().enumerate() {
            let expected = 400.0 * (4 - i) as f64 / 10.0;
            assert!(
                (*n as f64 - expected).abs() <= 4.0 * expected.max(1.0).sqrt() + 1.0,
                "{seen:?}"
            );
        }
    }

    #[test]
    fn strings_round_trip_and_bad_ones_quote_the_grammar() {
        for s in [
            "min",
            "mean",
            "max",
            "first",
            "redq(2)",
            "trimmed-mean(1,1)",
            "mean-std(0.5)",
            "lerp(min,lerp(mean,max,0.5),0.25)",
        ] {
            let rule: AggregateRule = s.parse().unwrap();
            assert_eq!(rule.to_string(), s);
        }
        for bad in [
            "median",
            "redq",
            "redq(x)",
            "redq(0)",
            "mean(1)",
            "lerp(min,mean)",
            "lerp(min,mean,2)",
            "trimmed-mean(1,1",
        ] {
            let e = bad.parse::<AggregateRule>().unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains("Grammar: rule :="), "{e}");
        }
        assert!(AggregateRule::SubsetMin { m: 6 }.validate(5).is_err());
        assert!(
            AggregateRule::TrimmedMean {
                drop_low: 2,
                drop_high: 3
            }
            .validate(5)
            .is_err()
        );
    }
}
