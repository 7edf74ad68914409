#!/usr/bin/env bash
# The wheel a user installs: scripts/build_wheel.sh builds it; then a fresh venv, with no Rust
# toolchain on PATH (nor cargo's home, nor rustup's), installs it with its dependencies from PyPI
# and trains bc3.SAC for a few hundred steps on Gymnasium's Pendulum-v1 and natively on
# Hopper-v5. Fails if the wheel is not manylinux-tagged, carries libmujoco or unstripped symbols,
# or needs anything the Rust toolchain provides.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
deps="$(realpath -m "$root/.deps")"
say() { printf 'test_wheel.sh: %s\n' "$*" >&2; }
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
wheel="$("$root/scripts/build_wheel.sh" "$work/dist" | tail -n 1)"
case "$(basename "$wheel")" in
  *-manylinux_*_x86_64.whl) ;;
  *) say "not a manylinux wheel: $wheel"; exit 1 ;;
esac
if unzip -l "$wheel" | grep -q 'libmujoco'; then
  say "the wheel carries libmujoco (the mujoco wheel's to provide)"; exit 1
fi
unzip -q -d "$work/unpacked" "$wheel" 'bc3/_bc3*.so'
if file "$work/unpacked"/bc3/_bc3*.so | grep -q 'not stripped'; then
  say "the extension is not stripped"; exit 1
fi
# PATH without any directory that holds cargo, rustc or rustup.
clean_path=""
IFS=: read -ra dirs <<<"$PATH"
for d in "${dirs[@]}"; do
  if [ -x "$d/cargo" ] || [ -x "$d/rustc" ] || [ -x "$d/rustup" ]; then continue; fi
  clean_path="${clean_path:+$clean_path:}$d"
done
python="$(command -v python3)"
venv="$work/venv"
env -i HOME="$HOME" PATH="$clean_path" "$python" -m venv "$venv"
say "pip install $(basename "$wheel") in a venv without cargo on PATH"
env -i HOME="$HOME" PATH="$venv/bin:$clean_path" "$venv/bin/python" -m pip install \
  --disable-pip-version-check --quiet "$wheel" "gymnasium[mujoco]>=1.0"
cd "$work"
env -i HOME="$HOME" PATH="$venv/bin:$clean_path" "$venv/bin/python" - <<'PY'
import shutil
assert shutil.which("cargo") is None and shutil.which("rustc") is None, "a Rust toolchain is on PATH"
import gymnasium
import bc3

model = bc3.SAC("MlpPolicy", gymnasium.make("Pendulum-v1"), learning_starts=100, batch_size=32,
                policy_kwargs=dict(net_arch=[16, 16]), seed=0, bc3_out=None)
model.learn(300)
assert model.num_timesteps == 300, model.num_timesteps
action, _ = model.predict(gymnasium.make("Pendulum-v1").reset(seed=0)[0], deterministic=True)
assert action.shape == (1,), action.shape
native = bc3.Agent("bc3", "Hopper-v5", seed=0, out="runs",
                   overrides={"trainer.learning_starts": 100, "trainer.eval_every": 0,
                              "agent.hidden": [16, 16], "agent.batch_size": 32})
native.learn(300, progress_bar=False, rerun="off")
assert native.num_timesteps == 300
print(f"test_wheel.sh: trained from the wheel without Rust (bc3 {bc3.__version__})")
PY
say "ok"
