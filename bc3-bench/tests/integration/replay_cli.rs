//! `bc3-bench replay` end to end: files in the documented formats in, Gymnasium's recorded
//! trajectory out; bad input is refused with a message naming the problem.

use bc3_tests::{close, load_fixture};

use crate::common::{bc3_bench, scratch};

#[test]
fn replay_reproduces_gymnasium_and_stops_at_termination() {
    let fx = load_fixture("Hopper-v5");
    let ep = &fx.episodes[0];
    let dir = scratch("ok");
    let state = dir.join("state.json");
    let actions = dir.join("actions.json");
    let out = dir.join("traj.json");
    std::fs::write(
        &state,
        serde_json::json!({"qpos": ep.qpos, "qvel": ep.qvel}).to_string(),
    )
    .unwrap();
    // Extra actions after the termination must not be replayed.
    let mut acts = ep.actions.clone();
    acts.extend(std::iter::repeat_n(vec![0.0f32; 3], 5));
    std::fs::write(&actions, serde_json::to_string(&acts).unwrap()).unwrap();

    let status = bc3_bench()
        .args(["replay", "--env", "Hopper-v5", "--state"])
        .arg(&state)
        .arg("--actions")
        .arg(&actions)
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());

    let traj: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let steps = traj["steps"].as_array().unwrap();
    assert_eq!(steps.len(), ep.steps.len(), "must stop after the first terminated step");
    assert!(steps.last().unwrap()["terminated"].as_bool().unwrap());
    for (got, want) in steps.iter().zip(&ep.steps) {
        let obs: Vec<f64> = serde_json::from_value(got["obs"].clone()).unwrap();
        assert!(obs.iter().zip(&want.obs).all(|(g, w)| close(*g, *w, 1e-6, 1e-9)));
        assert!(close(got["reward"].as_f64().unwrap(), want.reward, 1e-6, 1e-9));
        assert!(close(
            got["info"]["reward_forward"].as_f64().unwrap(),
            want.info["reward_forward"],
            1e-6,
            1e-9
        ));
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn replay_rejects_bad_input_with_clear_messages() {
    let dir = scratch("bad");
    let state = dir.join("state.json");
    let actions = dir.join("actions.json");
    let out = dir.join("traj.json");
    std::fs::write(&actions, "[[0.0, 0.0, 0.0]]").unwrap();

    let run = |env: &str| {
        let o = bc3_bench()
            .args(["replay", "--env", env, "--state"])
            .arg(&state)
            .arg("--actions")
            .arg(&actions)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };

    std::fs::write(&state, r#"{"qpos": [1.0]}"#).unwrap();
    let msg = run("Hopper-v5");
    assert!(msg.contains("state file") && msg.contains("qvel"), "{msg}");

    std::fs::write(&state, r#"{"qpos": [0, 1.25, 0, 0, 0, 0], "qvel": [0, 0, 0]}"#).unwrap();
    let msg = run("Hopper-v5");
    assert!(msg.contains("qvel has length 3, expected 6"), "{msg}");

    std::fs::write(&state, r#"{"qpos": [0, 1.25, 0, 0, 0, 0], "qvel": [0, 0, 0, 0, 0, 0]}"#).unwrap();
    let msg = run("Hoper-v5");
    assert!(
        msg.contains("unknown environment 'Hoper-v5'") && msg.contains("Hopper-v5"),
        "{msg}"
    );

    std::fs::write(&actions, "[[0.0, 0.0]]").unwrap();
    let msg = run("Hopper-v5");
    assert!(msg.contains("action 0 has 2 values but Hopper-v5 takes 3"), "{msg}");
    assert!(!out.exists(), "nothing may be written on bad input");
    std::fs::remove_dir_all(dir).ok();
}
