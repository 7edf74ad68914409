//! Checkpoints written by an earlier bc3 keep loading, and a resume reproduces a run's bits.
//! `tests/fixtures/checkpoints/` holds small checkpoints committed when their format was current
//! (format 4: SAC and BC3 on Hopper-v5 after 300 env steps, 100 of them with updates), one pair
//! per matrix-product kernel and CPU code path: `*-format4.bc3` written with MKL on an Intel Xeon
//! with AVX-512 (2026-12-15), `*-format4-gemm.bc3` with the gemm crate's AVX2/FMA kernels (an AMD
//! Zen 3, 2026-12-17) and `*-format4-gemm-avx512.bc3` with its AVX-512 kernels (an AMD Zen 4,
//! 2026-12-20). Two kinds of test read them:
//!
//! 1. **The format loads** (`format_4_fixtures_load_with_every_field_as_written`): every field
//!    of each file comes back as written: counters, config, kernel, and a digest of every
//!    network's and optimiser's bytes, every RNG stream's position and every replay transition,
//!    against `format4-fields.toml` (recorded once, when the files were current). No arithmetic
//!    runs, so this kind never changes: a format change that does not migrate format 4 fails it.
//! 2. **A resume reproduces the run** (`..._resumes_exactly_on_its_code_path`): the fixture,
//!    resumed under the kernel that wrote it, continues exactly as a run from the same start
//!    that never stopped. This kind depends on the training arithmetic: an intended change to it
//!    (a new kernel path, another rounding) makes today's straight run leave the fixture's
//!    state, and is the one case in which its fixtures may be replaced, by new files of the
//!    current format written on each code path (`BC3_WRITE_FIXTURES=1`, see below), with the
//!    change and its size said in the commit. The files of kind 1 stay as they are.
//!
//! Bits are per kernel and CPU code path, so each fixture is compared bit for bit where this
//! machine runs the code path that wrote it, and elsewhere every logged number to a relative
//! [`REL`], 40x the rounding seen there. The gemm crate runs its AVX-512 kernels where the CPU has
//! `avx512f` (its own rule; bc3 builds it with the `x86-v4` feature since 2026-12-20) and its
//! AVX2/FMA kernels on every other x86-64 with FMA: the AVX2 fixtures matched bit for bit on
//! Zen 2 and Zen 3 (and on Zen 5, before the AVX-512 kernels were turned on); resumed on the
//! Zen 4's AVX-512 kernels they differ by a relative 2.2e-7 at most. MKL picks its code path by
//! CPU vendor and model: its fixtures are exact on Intel CPUs with AVX-512 (the path that wrote
//! them). An AMD CPU with AVX-512 (Zen 5) is "elsewhere": MKL reports it as generic "Intel(R)
//! Architecture processors" (`MKL_VERBOSE`) and rounds differently from the Xeon (relative 1.7e-7
//! on the first update after resuming).
//!
//! To add the fixture of a new format, kernel or code path (never replace a format's files of
//! kind 1), on a machine that runs that path:
//! `BC3_WRITE_FIXTURES=1 cargo test --release --workspace --test integration checkpoint_fixture`,
//! then commit the new files (and the new entries of `format4-fields.toml`).

use std::path::PathBuf;

use bc3_agents::checkpoint::format4;
use bc3_agents::{Agent, AgentBuilder, AgentConfig, Checkpoint, Event, MemorySink, Trainer, TrainerConfig};
use bc3_core::kernels::blas::{Kernel, with_kernel};
use bc3_core::{Env, device_by_name};
use bc3_envs::{EnvOptions, make};

/// Env steps in the fixture; the test resumes for [`MORE`] after them.
const AT: u64 = 300;
const MORE: u64 = 60;
const AGENT_SEED: u64 = 5;
/// How far a logged number may move on another CPU code path: 2.3e-7 was the worst seen (MKL's
/// fixtures on an AMD Zen 3, 2026-12-17), so this leaves a 40x margin.
const REL: f64 = 1e-5;
const ENV: &str = "Hopper-v5";

/// A kernel and the CPU code path it ran on when it wrote a pair of fixtures.
#[derive(Clone, Copy, Debug)]
enum CodePath {
    /// MKL's AVX-512 path on an Intel CPU.
    MklIntelAvx512,
    /// The gemm crate's AVX2/FMA kernels.
    GemmAvx2,
    /// The gemm crate's AVX-512 kernels.
    GemmAvx512,
}

impl CodePath {
    fn kernel(self) -> Kernel {
        match self {
            CodePath::MklIntelAvx512 => Kernel::Mkl,
            CodePath::GemmAvx2 | CodePath::GemmAvx512 => Kernel::Gemm,
        }
    }

    /// The committed fixture of preset `name` written on this path.
    fn fixture(self, name: &str) -> PathBuf {
        let suffix = match self {
            CodePath::MklIntelAvx512 => "",
            CodePath::GemmAvx2 => "-gemm",
            CodePath::GemmAvx512 => "-gemm-avx512",
        };
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join(format!("fixtures/checkpoints/{name}-hopper-format4{suffix}.bc3"))
    }

    /// Whether this machine runs [`Self::kernel`] on this path: the gemm crate's AVX-512
    /// kernels where the CPU has `avx512f` (the crate's own rule), its AVX2/FMA ones where FMA is
    /// present without AVX-512; MKL's AVX-512 path on Intel CPUs with AVX-512 (MKL takes another
    /// path on AMD CPUs with AVX-512).
    fn runs_here(self) -> bool {
        match self {
            CodePath::MklIntelAvx512 => bc3_core::kernels::blas::cpu_prefers_mkl(),
            CodePath::GemmAvx2 => bc3_core::kernels::blas::gemm_code_path() == "AVX2/FMA",
            CodePath::GemmAvx512 => bc3_core::kernels::blas::gemm_code_path() == "AVX-512",
        }
    }
}

/// `a` and `b` (Debug renderings of one event) agree in everything but their numbers, integers
/// exactly and every other number to a relative `rel` (absolute below 1e-6); the worst relative
/// difference, or why not.
fn numbers_close(a: &str, b: &str, rel: f64) -> Result<f64, String> {
    let numeric = |c: char| c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E');
    let runs = |s: &str| {
        let mut out: Vec<(bool, String)> = Vec::new();
        for c in s.chars() {
            match out.last_mut() {
                Some((kind, run)) if *kind == numeric(c) => run.push(c),
                _ => out.push((numeric(c), c.to_string())),
            }
        }
        out
    };
    let (ra, rb) = (runs(a), runs(b));
    if ra.len() != rb.len() {
        return Err("different shapes".into());
    }
    let mut worst = 0.0f64;
    for ((_, x), (_, y)) in ra.iter().zip(&rb) {
        let integer = |t: &str| !t.contains(['.', 'e', 'E']);
        match (x.parse::<f64>(), y.parse::<f64>()) {
            (Ok(_), Ok(_)) if integer(x) && integer(y) && x != y => return Err(format!("{x} vs {y}")),
            (Ok(p), Ok(q)) => {
                let d = (p - q).abs() / p.abs().max(q.abs()).max(1e-6);
                worst = worst.max(d);
                if d > rel {
                    return Err(format!("{x} vs {y}: relative {d:.2e}"));
                }
            }
            _ if x == y => {}
            _ => return Err(format!("'{x}' vs '{y}'")),
        }
    }
    Ok(worst)
}

/// The fixtures' run: small networks so the files stay small, bias states kept (the buffer's
/// simulator states are part of the format).
fn configs(preset: AgentConfig) -> (AgentConfig, TrainerConfig) {
    let agent = AgentConfig {
        hidden: vec![16, 16],
        batch_size: 32,
        ..preset
    };
    let trainer = TrainerConfig {
        total_steps: AT + MORE,
        learning_starts: 200,
        eval_every: 150,
        eval_episodes: 1,
        buffer_capacity: 1_000,
        keep_states: true,
        seed: 4,
        checkpoint_every: 0,
        ..TrainerConfig::default()
    };
    (agent, trainer)
}

fn build(config: &AgentConfig) -> (Box<dyn Agent>, Box<dyn Env>, Box<dyn Env>) {
    let device = device_by_name("flex").unwrap();
    let env = make(ENV, &EnvOptions::default()).unwrap();
    let eval_env = make(ENV, &EnvOptions::default()).unwrap();
    let agent = AgentBuilder::new(config.clone())
        .build(env.observation_space().dim(), env.action_space(), AGENT_SEED, &device)
        .unwrap();
    (agent, env, eval_env)
}

/// Events that describe learning (throughput is wall-clock).
fn learning(sink: MemorySink) -> Vec<Event> {
    sink.events
        .into_iter()
        .filter(|e| !matches!(e, Event::Throughput { .. }))
        .collect()
}

fn check(preset: AgentConfig, path: CodePath) {
    let kernel = path.kernel();
    if kernel == Kernel::Mkl && bc3_core::kernels::blas::mkl().is_none() {
        assert!(
            std::env::var("BC3_REQUIRE_MKL").is_err(),
            "BC3_REQUIRE_MKL is set but MKL did not load"
        );
        eprintln!("MKL not present: skipped");
        return;
    }
    with_kernel(kernel, || check_on(preset, path));
}

/// [`check`] on the calling thread, whose products run `code_path`'s kernel.
fn check_on(preset: AgentConfig, code_path: CodePath) {
    let name = preset.name.clone();
    let (agent_config, trainer_config) = configs(preset);
    let path = code_path.fixture(&name);
    let exact = code_path.runs_here();
    if std::env::var_os("BC3_WRITE_FIXTURES").is_some() && !path.exists() && exact {
        let (mut a, mut env, mut eval_env) = build(&agent_config);
        let mut t = Trainer::new(trainer_config.clone(), a.as_mut(), env.as_mut(), eval_env.as_mut());
        t.run_until(AT, &mut MemorySink::default()).unwrap();
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        t.save(&path).unwrap();
        eprintln!("wrote {}", path.display());
    }
    // That it loads with every field as written is kind 1's test; here it is resumed.
    let checkpoint = Checkpoint::load(&path).unwrap_or_else(|e| {
        panic!("{name}: the committed fixture no longer loads: migrate its format in Checkpoint::load ({e})")
    });

    // The same run, never stopped.
    let (mut a, mut env, mut eval_env) = build(&agent_config);
    let mut straight = MemorySink::default();
    let mut t = Trainer::new(trainer_config, a.as_mut(), env.as_mut(), eval_env.as_mut());
    t.run_until(AT, &mut MemorySink::default()).unwrap();
    t.run_until(AT + MORE, &mut straight).unwrap();
    let straight = learning(straight);

    // The fixture, resumed by today's code into fresh objects.
    let (mut a, mut env, mut eval_env) = build(&agent_config);
    let mut t = Trainer::resume(checkpoint, a.as_mut(), env.as_mut(), eval_env.as_mut()).unwrap();
    let mut resumed = MemorySink::default();
    t.run_until(AT + MORE, &mut resumed).unwrap();
    let resumed = learning(resumed);

    assert!(straight.len() as u64 >= MORE, "{name}: {} events", straight.len());
    assert_eq!(straight.len(), resumed.len(), "{name}: event counts");
    let mut worst = 0.0f64;
    for (i, (s, r)) in straight.iter().zip(&resumed).enumerate() {
        if exact {
            assert_eq!(
                s, r,
                "{name} ({code_path:?}): event {i} after the fixture's step differs from the straight run"
            );
        } else {
            let d = numbers_close(&format!("{s:?}"), &format!("{r:?}"), REL).unwrap_or_else(|e| {
                panic!(
                    "{name} ({code_path:?}, not this CPU's code path): event {i} differs beyond rounding: {e}\n{s:?}\n{r:?}"
                )
            });
            worst = worst.max(d);
        }
    }
    if !exact {
        eprintln!(
            "{name} ({code_path:?}): not this CPU's code path: compared to a relative {REL:e}, worst {worst:.2e}"
        );
    }
}

/// What kind 1 compares: each field of a loaded checkpoint as a value or a digest. A field's
/// digest is recorded in `format4-fields.toml` once, when the test first digests it, and never
/// changes after.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct Fields {
    env: String,
    step: u64,
    updates: u64,
    kernel: Option<String>,
    buffer_len: usize,
    /// FNV-1a 64 of every transition's observation, action, reward, next observation and flag.
    buffer: String,
    /// FNV-1a 64 of every transition's simulator state (the bias experiment restores them).
    buffer_states: String,
    /// FNV-1a 64 of the loop state: episode counters and return, observation, the training
    /// env's simulator state, the warm-up stream's position, every evaluation.
    loop_state: String,
    /// How far each output file reached (`file -> bytes`).
    outputs: std::collections::BTreeMap<String, u64>,
    /// FNV-1a 64 of each network's burnpack bytes.
    modules: std::collections::BTreeMap<String, String>,
    /// FNV-1a 64 of each optimiser's burnpack bytes.
    optimizers: std::collections::BTreeMap<String, String>,
    /// Each RNG stream as `seed digest / stream / word position`.
    rngs: std::collections::BTreeMap<String, String>,
}

/// FNV-1a, 64 bits: a digest that is the same on every machine and Rust version.
fn fnv(bytes: impl IntoIterator<Item = u8>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The digest of each named byte blob.
fn blobs<'a, B: AsRef<[u8]> + 'a>(
    m: impl IntoIterator<Item = (&'a String, &'a B)>,
) -> std::collections::BTreeMap<String, String> {
    m.into_iter()
        .map(|(k, v)| (k.clone(), fnv(v.as_ref().iter().copied())))
        .collect()
}

/// An RNG stream's position as `seed digest / stream / word position`.
fn rng_position(r: &rand_chacha::ChaCha8Rng) -> String {
    format!("{} / {} / {}", fnv(r.get_seed()), r.get_stream(), r.get_word_pos())
}

/// A simulator state's bytes.
fn sim_bytes(s: &bc3_core::SimState) -> Vec<u8> {
    let mut out: Vec<u8> = s.physics.iter().chain(&s.aux).flat_map(|x| x.to_le_bytes()).collect();
    out.extend(s.elapsed_steps.to_le_bytes());
    out
}

/// What both formats hold in the same shape, borrowed from either.
struct Shared<'a> {
    env: &'a str,
    kernel: Option<String>,
    state: &'a bc3_agents::LoopState,
    buffer: &'a bc3_core::ReplayBuffer,
    outputs: &'a bc3_agents::SinkMarks,
    updates: u64,
    modules: &'a std::collections::BTreeMap<String, serde_bytes::ByteBuf>,
    optimizers: &'a std::collections::BTreeMap<String, serde_bytes::ByteBuf>,
    rngs: &'a std::collections::BTreeMap<String, rand_chacha::ChaCha8Rng>,
}

fn fields(c: Shared<'_>) -> Fields {
    let floats = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let b = c.buffer;
    let mut buffer = Vec::new();
    let mut states = Vec::new();
    for i in 0..b.len() {
        buffer.extend(floats(b.obs(i)));
        buffer.extend(floats(b.action(i)));
        buffer.extend(b.reward(i).to_le_bytes());
        buffer.extend(floats(b.next_obs(i)));
        buffer.push(u8::from(b.terminated(i)));
        match b.state(i) {
            Some(s) => states.extend(sim_bytes(s)),
            None => states.push(0xff),
        }
    }
    let st = c.state;
    let mut loop_state: Vec<u8> = Vec::new();
    loop_state.extend(st.step.to_le_bytes());
    loop_state.extend(st.episodes.to_le_bytes());
    loop_state.extend(st.episode_return.to_le_bytes());
    loop_state.extend(st.episode_len.to_le_bytes());
    loop_state.extend(st.obs.iter().flat_map(|x| x.to_le_bytes()));
    loop_state.extend(sim_bytes(&st.env));
    loop_state.extend(rng_position(&st.warmup_rng).into_bytes());
    for (step, mean) in &st.evaluations {
        loop_state.extend(step.to_le_bytes());
        loop_state.extend(mean.to_le_bytes());
    }
    Fields {
        env: c.env.to_owned(),
        step: st.step,
        updates: c.updates,
        kernel: c.kernel,
        buffer_len: b.len(),
        buffer: fnv(buffer),
        buffer_states: fnv(states),
        loop_state: fnv(loop_state),
        outputs: c.outputs.clone(),
        modules: blobs(c.modules),
        optimizers: blobs(c.optimizers),
        rngs: c.rngs.iter().map(|(k, r)| (k.clone(), rng_position(r))).collect(),
    }
}

/// The fields of a format-4 file as written.
fn fields4(c: &format4::Checkpoint) -> Fields {
    fields(Shared {
        env: &c.env,
        kernel: c.kernel.clone(),
        state: &c.state,
        buffer: &c.buffer,
        outputs: &c.outputs,
        updates: c.agent.updates,
        modules: &c.agent.modules,
        optimizers: &c.agent.optimizers,
        rngs: &c.agent.rngs,
    })
}

/// The same fields of a format-5 checkpoint (the kernel from its last part's provenance,
/// `None` where that is unknown, as format 4 wrote it).
fn fields5(c: &Checkpoint) -> Fields {
    let kernel = c.provenance().kernel;
    fields(Shared {
        env: &c.env,
        kernel: (kernel != bc3_agents::provenance::UNKNOWN).then_some(kernel),
        state: &c.state,
        buffer: &c.buffer,
        outputs: &c.outputs,
        updates: c.agent.updates,
        modules: &c.agent.modules,
        optimizers: &c.agent.optimizers,
        rngs: &c.agent.rngs,
    })
}

/// Every committed format-4 fixture: `(manifest key, file, preset)`.
fn format4_fixtures() -> Vec<(String, PathBuf, AgentConfig, CodePath)> {
    let mut out = Vec::new();
    for path in [CodePath::MklIntelAvx512, CodePath::GemmAvx2, CodePath::GemmAvx512] {
        for preset in [AgentConfig::sac(), AgentConfig::bc3()] {
            let file = path.fixture(&preset.name);
            let key = file.file_stem().and_then(|s| s.to_str()).expect("name").to_owned();
            out.push((key, file, preset, path));
        }
    }
    out
}

fn manifest_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/checkpoints/format4-fields.toml")
}

/// The recorded fields, file by file, as TOML tables (a field recorded later than the others
/// is simply one more key).
fn recorded_fields() -> std::collections::BTreeMap<String, toml::Table> {
    std::fs::read_to_string(manifest_path())
        .ok()
        .map(|t| toml::from_str(&t).expect("format4-fields.toml parses"))
        .unwrap_or_default()
}

/// Kind 1: each committed format-4 file reads back with every field as it was written,
/// recorded in `format4-fields.toml` (no arithmetic runs: this never changes with the training
/// code). `BC3_WRITE_FIXTURES=1` records a field the manifest lacks; it never changes one.
#[test]
fn format_4_fixtures_load_with_every_field_as_written() {
    let mut recorded = recorded_fields();
    let write = std::env::var_os("BC3_WRITE_FIXTURES").is_some();
    let mut missing = Vec::new();
    for (key, file, preset, path) in format4_fixtures() {
        let checkpoint = format4::read(&file).unwrap_or_else(|e| panic!("{key}: {e}"));
        let (agent_config, trainer_config) = configs(preset);
        assert_eq!(checkpoint.agent.config, agent_config, "{key}: the agent config");
        assert_eq!(checkpoint.trainer, trainer_config, "{key}: the trainer config");
        // The MKL fixtures predate the checkpoint's kernel field (they were written with MKL).
        assert_eq!(
            checkpoint.kernel.as_deref().unwrap_or(Kernel::Mkl.name()),
            path.kernel().name(),
            "{key}: the kernel that wrote it"
        );
        let got = toml::Table::try_from(fields4(&checkpoint)).expect("fields as TOML");
        assert_eq!(
            (
                got["step"].as_integer(),
                got["updates"].as_integer(),
                got["buffer_len"].as_integer()
            ),
            (Some(AT as i64), Some((AT - 200) as i64), Some(AT as i64)),
            "{key}"
        );
        let want = recorded.entry(key.clone()).or_default();
        for (field, value) in got {
            match want.get(&field) {
                Some(w) => assert_eq!(w, &value, "{key}: field {field} no longer reads as written"),
                None if write => {
                    want.insert(field, value);
                }
                None => missing.push(format!("{key}.{field}")),
            }
        }
    }
    if write {
        std::fs::write(manifest_path(), toml::to_string(&recorded).expect("toml")).expect("writing the manifest");
    }
    assert!(
        missing.is_empty(),
        "no recorded value for {missing:?} in {}",
        manifest_path().display()
    );
}

/// Format 4 migrates to format 5: every field it held comes through as written (the same
/// recorded digests), the rule names it lacked are the config's rules', and its one provenance
/// becomes the one unmetered part it can vouch for; the migrated checkpoint then round-trips
/// through a format-5 file unchanged.
#[test]
fn format_4_fixtures_migrate_to_format_5_with_every_field() {
    use bc3_core::Aggregate;
    let recorded = recorded_fields();
    let dir = std::env::temp_dir().join(format!("bc3-migrate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (key, file, preset, _) in format4_fixtures() {
        let raw = format4::read(&file).unwrap();
        let migrated = Checkpoint::load(&file).unwrap_or_else(|e| panic!("{key}: {e}"));
        let got = toml::Table::try_from(fields5(&migrated)).expect("fields as TOML");
        let want = &recorded[&key];
        assert_eq!(&got, want, "{key}: a field changed in the migration");
        assert_eq!(migrated.trainer, raw.trainer, "{key}");
        assert_eq!(migrated.agent.config, raw.agent.config, "{key}");
        assert_eq!(migrated.state, raw.state, "{key}: the loop state");
        for (which, rule) in [("target", &preset.target_rule), ("actor", &preset.actor_rule)] {
            assert_eq!(
                migrated.agent.rules.get(which),
                Some(&rule.name()),
                "{key}: {which} rule"
            );
        }
        // The fixtures predate the compute meter and provenance: one part, unmetered, known
        // by its kernel name alone (where the file recorded it).
        assert_eq!(
            migrated.parts,
            vec![bc3_agents::RunPart {
                provenance: bc3_agents::Provenance::unknown(raw.kernel.as_deref()),
                compute: None,
            }],
            "{key}"
        );
        let again = dir.join(format!("{key}.bc3"));
        migrated.save(&again).unwrap();
        let reread = Checkpoint::load(&again).unwrap();
        assert_eq!(
            toml::Table::try_from(fields5(&reread)).unwrap(),
            got,
            "{key}: format 5 round trip"
        );
        assert_eq!(reread.parts, migrated.parts);
        assert_eq!(reread.agent, migrated.agent);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A format-4 record with its compute parts: the last part gets the file's provenance (its
/// last writer's), the earlier ones an unknown one, since format 4 did not record them.
#[test]
fn format_4_compute_parts_migrate_with_the_last_writers_provenance_only() {
    use bc3_agents::{BuildInfo, ComputePart, Provenance};
    let file = CodePath::GemmAvx512.fixture("sac");
    let mut raw = format4::read(&file).unwrap();
    let part = |from, to| ComputePart {
        from_step: from,
        to_step: to,
        seconds: 1.5,
        threads: 2,
    };
    let writer = Provenance::current(&BuildInfo {
        commit: "last".into(),
        features: Vec::new(),
    });
    raw.compute = Some(vec![part(0, 100), part(100, 200), part(200, 300)]);
    raw.provenance = Some(writer.clone());
    let migrated = format4::migrate(raw);
    let provenances: Vec<&Provenance> = migrated.parts.iter().map(|p| &p.provenance).collect();
    assert_eq!(
        provenances,
        [&Provenance::unknown(None), &Provenance::unknown(None), &writer]
    );
    assert_eq!(
        migrated.compute(),
        Some(vec![part(0, 100), part(100, 200), part(200, 300)])
    );
    assert_eq!(migrated.provenance(), writer);
}

/// The one policy for unknown fields, both ways: a format-5 file with a field this reader does
/// not know (in any struct: the checkpoint, the agent state, the loop state, a part, a
/// provenance) is refused as damaged or newer, never read with the field dropped; one missing a
/// field is refused too (format 5 defaults none); a newer format is refused by its magic with
/// the fix; a checkpoint without rule names cannot resume.
#[test]
fn unknown_or_missing_fields_and_newer_formats_are_refused() {
    let dir = std::env::temp_dir().join(format!("bc3-policy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let checkpoint = Checkpoint::load(&CodePath::GemmAvx512.fixture("sac")).unwrap();
    let value = serde_json::to_value(&checkpoint).unwrap();
    let write = |name: &str, v: &serde_json::Value, magic: &[u8; 8]| {
        let path = dir.join(name);
        bc3_agents::write_sealed(&path, magic, &rmp_serde::to_vec_named(v).unwrap()).unwrap();
        path
    };
    // The unchanged value, re-encoded, still loads (so what fails below fails on the change).
    let same = Checkpoint::load(&write("same.bc3", &value, b"BC3CKPT5")).unwrap();
    assert_eq!(same.parts, checkpoint.parts);
    for at in ["", "/agent", "/state", "/parts/0", "/parts/0/provenance"] {
        let mut v = value.clone();
        v.pointer_mut(at)
            .and_then(serde_json::Value::as_object_mut)
            .unwrap_or_else(|| panic!("{at}"))
            .insert("from_a_newer_writer".into(), serde_json::json!(1));
        let err = Checkpoint::load(&write("extra.bc3", &v, b"BC3CKPT5"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("corrupted") && err.contains("from_a_newer_writer"),
            "an unknown field at '{at}' was not refused: {err}"
        );
    }
    for (at, field) in [("", "parts"), ("/agent", "rules"), ("/state", "evaluations")] {
        let mut v = value.clone();
        v.pointer_mut(at)
            .and_then(serde_json::Value::as_object_mut)
            .unwrap()
            .remove(field);
        let err = Checkpoint::load(&write("missing.bc3", &v, b"BC3CKPT5"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "a missing '{at}/{field}' was not refused: {err}");
    }
    let err = Checkpoint::load(&write("newer.bc3", &value, b"BC3CKPT6"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("format 6") && err.contains("newer bc3"), "{err}");
    // Rule names present but empty: the agent refuses to resume from it.
    let mut v = value.clone();
    v["agent"]["rules"] = serde_json::json!({});
    let no_rules = Checkpoint::load(&write("no-rules.bc3", &v, b"BC3CKPT5")).unwrap();
    let (agent_config, _) = configs(AgentConfig::sac());
    let (mut a, _, _) = build(&agent_config);
    let err = a.load_state(&no_rules.agent).unwrap_err().to_string();
    assert!(err.contains("names no target rule"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_format_4_sac_mkl_fixture_resumes_exactly_on_its_code_path() {
    check(AgentConfig::sac(), CodePath::MklIntelAvx512);
}

#[test]
fn the_format_4_bc3_mkl_fixture_resumes_exactly_on_its_code_path() {
    check(AgentConfig::bc3(), CodePath::MklIntelAvx512);
}

#[test]
fn the_format_4_sac_gemm_avx2_fixture_resumes_exactly_on_its_code_path() {
    check(AgentConfig::sac(), CodePath::GemmAvx2);
}

#[test]
fn the_format_4_bc3_gemm_avx2_fixture_resumes_exactly_on_its_code_path() {
    check(AgentConfig::bc3(), CodePath::GemmAvx2);
}

#[test]
fn the_format_4_sac_gemm_avx512_fixture_resumes_exactly_on_its_code_path() {
    check(AgentConfig::sac(), CodePath::GemmAvx512);
}

#[test]
fn the_format_4_bc3_gemm_avx512_fixture_resumes_exactly_on_its_code_path() {
    check(AgentConfig::bc3(), CodePath::GemmAvx512);
}

#[test]
fn numbers_are_compared_to_a_tolerance_and_everything_else_exactly() {
    let a = "Update { step: 301, metrics: M { loss: 0.28677921295166015, q: Some(-2.5e-3) } }";
    assert!(numbers_close(a, a, 0.0).is_ok_and(|d| d == 0.0));
    let b = "Update { step: 301, metrics: M { loss: 0.28677923, q: Some(-2.5e-3) } }";
    assert!(numbers_close(a, b, 1e-4).is_ok());
    assert!(numbers_close(a, b, 1e-9).is_err());
    let e = "Update { step: 301, metrics: M { loss: 0.28677921295166015, q: Some(-2.5e-3) } } 100001";
    assert!(
        numbers_close(&format!("{a} 100000"), e, 1e-4).is_err(),
        "integers exactly"
    );
    let c = "Update { step: 302, metrics: M { loss: 0.28677921295166015, q: Some(-2.5e-3) } }";
    assert!(numbers_close(a, c, 1e-4).is_err(), "an integer off by one");
    let d = "Update { step: 301, metrics: M { loss: 0.28677921295166015, q: None } }";
    assert!(numbers_close(a, d, 1e-4).is_err(), "a field's shape");
}

#[test]
fn the_cpu_vendor_is_read_from_cpuid() {
    #[cfg(target_arch = "x86_64")]
    {
        let vendor = bc3_core::kernels::blas::cpu_vendor();
        assert!(
            ["GenuineIntel", "AuthenticAMD", "HygonGenuine"].contains(&vendor.as_str()),
            "CPUID vendor {vendor:?}: the MKL fixtures' bit-exact check keys on it"
        );
        let proc = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        if let Some(line) = proc.lines().find(|l| l.starts_with("vendor_id")) {
            assert!(line.ends_with(&vendor), "{line:?} vs CPUID {vendor:?}");
        }
    }
}

/// Format 4 predates provenance: its files load with every provenance field unknown but the
/// kernel's name where they recorded it, and a resume from them warns with both values.
#[test]
fn format_4_fixtures_load_with_unknown_provenance_and_their_resume_warns() {
    use bc3_agents::{BuildInfo, Provenance};
    for (key, file, _, _) in format4_fixtures() {
        let raw = format4::read(&file).unwrap_or_else(|e| panic!("{key}: {e}"));
        assert!(
            raw.provenance.is_none(),
            "{key}: these format-4 files have no provenance"
        );
        let checkpoint = Checkpoint::load(&file).unwrap_or_else(|e| panic!("{key}: {e}"));
        let written = checkpoint.provenance();
        assert_eq!(
            written.kernel,
            raw.kernel
                .clone()
                .unwrap_or_else(|| bc3_agents::provenance::UNKNOWN.to_owned()),
            "the earliest format-4 files record no kernel name either"
        );
        for field in [
            &written.build_commit,
            &written.kernel_code_path,
            &written.kernel_library,
            &written.cpu,
        ] {
            assert_eq!(field, bc3_agents::provenance::UNKNOWN);
        }
        let now = Provenance::current(&BuildInfo::unknown());
        let warning = Provenance::resume_warning(&written, &now).expect("unknown differs from this process");
        assert!(
            warning.contains(&format!(
                "kernel_code_path: written by unknown, resuming on {}",
                now.kernel_code_path
            )),
            "{warning}"
        );
    }
}
