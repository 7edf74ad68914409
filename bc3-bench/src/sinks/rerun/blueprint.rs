//! The viewer's layout: one panel per quantity scale, the 3-D rollout, the whole run in view.

use rerun::blueprint::components::PlayState;
use rerun::blueprint::{Blueprint, Grid, Spatial3DView, TimePanel, TimeSeriesView};

/// The layout: evaluation and the 3-D rollout first, then one time-series panel per quantity
/// of its own scale (a loss of ~1 beside a Q of ~100 would be a flat line), all on `env_step`.
/// The time panel follows the newest data, so the series show the whole run so far rather than
/// playing from step 0.
pub(super) fn blueprint() -> Blueprint {
    let series = |name: &str, entities: &[&str]| {
        TimeSeriesView::new(name)
            .with_origin("/")
            .with_contents(entities.iter().map(|e| format!("/{e}")).collect::<Vec<_>>())
            .into()
    };
    Blueprint::new(Grid::new([
        series(
            "evaluation return",
            &["eval/mean_return", "eval/std_return", "eval/rollout_return"],
        ),
        Spatial3DView::new("rollout").with_origin("/rollout").into(),
        series("training episodes: return", &["train/episode_return"]),
        series("training episodes: length", &["train/episode_length"]),
        series("critic loss", &["train/critic_loss"]),
        series("actor loss", &["train/actor_loss"]),
        series("Q estimate (batch mean)", &["train/q_mean"]),
        series("entropy", &["train/entropy"]),
        series("temperature alpha and its loss", &["train/alpha", "train/alpha_loss"]),
        series("env steps per second", &["train/steps_per_s"]),
        series(
            "bias: estimate vs Monte-Carlo value",
            &[
                "bias/estimate",
                "bias/mean_estimate",
                "bias/true_value",
                "bias/soft_true_value",
            ],
        ),
        series(
            "bias: estimate - true value",
            &["bias/bias", "bias/mean_bias", "bias/soft_bias"],
        ),
        series("bias: std of Q across critics", &["bias/member_std"]),
        series("normalised bias", &["bias/normalized_bias"]),
    ]))
    .with_time_panel(
        TimePanel::new()
            .with_timeline("env_step")
            .with_play_state(PlayState::Following),
    )
}
