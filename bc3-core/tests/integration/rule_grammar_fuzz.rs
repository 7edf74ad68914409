//! Fuzzing the aggregation-rule grammar (`"mean"`, `"redq(2)"`, `"lerp(min,mean,0.25)"`, ...):
//! any string parses to a rule or to an error naming the problem, never a panic; a rule that
//! validates for K members reduces any `[K, N]` estimate to `N` finite values.

use bc3_core::burn::tensor::{Device, Distribution, Tensor};
use bc3_core::{Aggregate, AggregateCtx, AggregateRule};
use proptest::prelude::*;

/// Strings near the grammar (rule names, brackets, numbers, commas) and arbitrary text.
fn rule_text() -> impl Strategy<Value = String> {
    prop_oneof![
        "[a-z\\-]{0,12}(\\([0-9a-z,.\\- ]{0,16}\\))?",
        "(min|max|mean|first|redq|trimmed-mean|mean-std|lerp)\\(([0-9.\\-]{0,4},?){0,4}\\)",
        "lerp\\((min|mean|max|redq\\([0-9]\\)),(min|mean|lerp\\(min,max,0.5\\)),[0-9.\\-e]{0,5}\\)",
        any::<String>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn any_text_parses_or_errors_and_valid_rules_give_finite_values(text in rule_text(), k in 1usize..8) {
        match text.parse::<AggregateRule>() {
            Err(e) => prop_assert!(!e.to_string().is_empty()),
            Ok(rule) => {
                if rule.validate(k).is_ok() {
                    let device = Device::flex();
                    let q = Tensor::<2>::random([k, 6], Distribution::Normal(0.0, 10.0), &device);
                    let v = rule.aggregate(q, &mut AggregateCtx::new(1));
                    let values: Vec<f32> = v.into_data().iter::<f32>().collect();
                    prop_assert_eq!(values.len(), 6);
                    prop_assert!(values.iter().all(|x| x.is_finite()), "{} gave {:?}", text, values);
                }
            }
        }
    }
}
