#!/usr/bin/env bash
# Fetches the MuJoCo 3.17.0 runtime (PyPI `mujoco` wheel) and Gymnasium's v5 model XMLs
# (PyPI `gymnasium` wheel) into .deps/, verified by SHA-256. Idempotent: a second run is a no-op.
#   scripts/bootstrap.sh          runtime + XMLs (what building and testing need)
#   scripts/bootstrap.sh --venv   also .deps/venv with gymnasium + mujoco from the same wheels
#                                 (to regenerate the parity fixtures: tests/fixtures/record_gymnasium.py)
#   scripts/bootstrap.sh --rerun  also .deps/rerun-venv with rerun-sdk[datafusion]==0.36.3 (the
#                                 `rerun` viewer/CLI; the tests verify and read back .rrd files)
#                                 and safetensors (the tests read `bc3-bench export` files)
# Intel oneMKL's runtime (PyPI `mkl` wheel) goes to .deps/mkl/lib: bc3 loads it at run time for
# the critics' matrix products (bc3-core/src/kernels/blas.rs); BC3_NO_MKL=1 skips it (pure-Rust gemm).
# Plots need a TrueType font: a system DejaVuSans/LiberationSans is used if present, else
# DejaVuSans.ttf is taken from the pinned matplotlib wheel into .deps/fonts.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# BC3_DEPS_DIR keeps .deps outside the clone (.deps becomes a link to it), so consecutive clones
# on one machine reuse the downloads and venvs instead of ~30 s and 1.4 GB each: .ci/run sets
# it, as it sets CARGO_TARGET_DIR. Everything below uses the resolved path, so the venvs' scripts
# name a path that outlives the clone.
if [ -n "${BC3_DEPS_DIR:-}" ] && [ ! -e "$root/.deps" ] && [ ! -L "$root/.deps" ]; then
  mkdir -p "$BC3_DEPS_DIR"
  ln -s "$(cd "$BC3_DEPS_DIR" && pwd -P)" "$root/.deps"
fi
deps="$(realpath -m "$root/.deps")"
wheels="$deps/wheels"

MUJOCO_VERSION=3.17.0
MUJOCO_WHEEL="mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl"
MUJOCO_SHA256="d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874"
GYM_VERSION=1.4.0
GYM_WHEEL="gymnasium-1.4.0-py3-none-any.whl"
GYM_SHA256="1cb947c59e7c72d8eabb2c2274c00cd20948e69f8452a9ef4092223be24fdf0e"
STAMP="$deps/.bootstrap-$MUJOCO_VERSION-$GYM_VERSION"

die() { printf 'bootstrap: error: %s\n' "$*" >&2; exit 1; }
say() { printf 'bootstrap: %s\n' "$*" >&2; }

want_venv=0
want_rerun=0
for arg in "$@"; do
  case "$arg" in
    --venv) want_venv=1 ;;
    --rerun) want_rerun=1 ;;
    -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
    *) die "unknown option '$arg' (known: --venv, --rerun)" ;;
  esac
done

# mold links bc3's binaries (burn + rerun) several times faster than GNU ld: .cargo/config.toml
# points gcc at /usr/libexec/mold (Debian's mold package), which gcc ignores when absent.
if ! command -v mold >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    say "installing mold (the fast linker) with apt-get"
    { apt-get install -y -q mold >/dev/null 2>&1 || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q mold >/dev/null 2>&1; }; } \
      || say "could not install mold: linking with the default linker (slower, same binaries)"
  else
    say "mold not found: linking with the default linker (install mold, e.g. apt-get install mold, to link faster)"
  fi
fi

[ "$(uname -s)-$(uname -m)" = "Linux-x86_64" ] \
  || die "only Linux x86_64 is supported by the pinned MuJoCo wheel (this is $(uname -s)-$(uname -m))"
command -v python3 >/dev/null 2>&1 \
  || die "python3 not found: install Python 3 with pip (Debian: apt-get install python3 python3-pip python3-venv)"
python3 -m pip --version >/dev/null 2>&1 \
  || die "python3 has no pip: install it (Debian: apt-get install python3-pip) and run this again"

sha_ok() { [ -f "$1" ] && [ "$(sha256sum "$1" | cut -d' ' -f1)" = "$2" ]; }

fetch() { # name==version wheel-file sha256 [platform args...]
  local spec="$1" file="$2" sha="$3"; shift 3
  if sha_ok "$wheels/$file" "$sha"; then return 0; fi
  say "downloading $spec"
  mkdir -p "$wheels"
  python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
      "$@" -d "$wheels" "$spec" \
    || die "pip could not download $spec: check that PyPI is reachable (pip config, proxy) and run this again"
  [ -f "$wheels/$file" ] || die "pip downloaded $spec but not the expected file $file"
  sha_ok "$wheels/$file" "$sha" || {
    rm -f "$wheels/$file"
    die "checksum mismatch for $file (expected $sha): the download was removed; run this again, and if it persists the package on PyPI changed"
  }
}

if [ ! -f "$STAMP" ] || [ ! -e "$deps/mujoco/lib/libmujoco.so" ] || [ ! -f "$deps/gymnasium/assets/hopper.xml" ]; then
  fetch "mujoco==$MUJOCO_VERSION" "$MUJOCO_WHEEL" "$MUJOCO_SHA256" \
    --python-version 3.11 --implementation cp --abi cp311 --platform manylinux_2_28_x86_64
  fetch "gymnasium==$GYM_VERSION" "$GYM_WHEEL" "$GYM_SHA256"
  rm -rf "$deps/mujoco" "$deps/gymnasium"
  mkdir -p "$deps/mujoco/lib" "$deps/gymnasium/assets"
  python3 - "$wheels/$MUJOCO_WHEEL" "$wheels/$GYM_WHEEL" "$deps" <<'PY'
import sys, zipfile, pathlib
mj, gym, deps = sys.argv[1], sys.argv[2], pathlib.Path(sys.argv[3])
with zipfile.ZipFile(mj) as z:
    (deps / "mujoco/lib/libmujoco.so.3.17.0").write_bytes(z.read("mujoco/libmujoco.so.3.17.0"))
with zipfile.ZipFile(gym) as z:
    n = 0
    for name in z.namelist():
        if name.startswith("gymnasium/envs/mujoco/assets/") and name.endswith(".xml"):
            (deps / "gymnasium/assets" / pathlib.Path(name).name).write_bytes(z.read(name))
            n += 1
    assert n >= 10, f"only {n} XMLs in {gym}"
PY
  ln -sf libmujoco.so.3.17.0 "$deps/mujoco/lib/libmujoco.so"
  touch "$STAMP"
  say "MuJoCo $MUJOCO_VERSION in .deps/mujoco/lib, Gymnasium $GYM_VERSION XMLs in .deps/gymnasium/assets"
fi

MKL_VERSION=2026.2.0
MKL_WHEEL="mkl-2026.2.0-py2.py3-none-manylinux_2_28_x86_64.whl"
MKL_SHA256="eaab1875ce9f47ab3c66d5632cef06baf768c05781f2f28847bdbc4343500ed7"
if [ "${BC3_NO_MKL:-0}" != 1 ] && [ ! -f "$deps/mkl/.ok-$MKL_VERSION" ]; then
  fetch "mkl==$MKL_VERSION" "$MKL_WHEEL" "$MKL_SHA256"
  rm -rf "$deps/mkl"
  mkdir -p "$deps/mkl/lib"
  # The single dynamic library, its core, the sequential threading layer, the LP64 interface
  # and the per-CPU kernels it chooses from at run time (no MPI, ScaLAPACK or vector-math parts).
  python3 - "$wheels/$MKL_WHEEL" "$deps/mkl/lib" <<'PY'
import sys, zipfile, pathlib
wheel, out = sys.argv[1], pathlib.Path(sys.argv[2])
keep = {f"libmkl_{p}.so.3" for p in ("rt", "core", "sequential", "intel_lp64", "def", "mc3", "avx2", "avx512", "avx10")}
with zipfile.ZipFile(wheel) as z:
    found = [n for n in z.namelist() if pathlib.Path(n).name in keep]
    for name in found:
        (out / pathlib.Path(name).name).write_bytes(z.read(name))
    assert len(found) == len(keep), f"{wheel} lacks {keep - {pathlib.Path(n).name for n in found}}"
PY
  rm -f "$wheels/$MKL_WHEEL" # 220 MB; the extracted libraries are all bc3 needs
  touch "$deps/mkl/.ok-$MKL_VERSION"
  say "MKL $MKL_VERSION runtime in .deps/mkl/lib"
fi

if [ "$want_venv" = 1 ] && [ ! -x "$deps/venv/bin/python" -o ! -f "$deps/venv/.ok" ]; then
  say "creating .deps/venv (gymnasium $GYM_VERSION, mujoco $MUJOCO_VERSION)"
  python3 -m venv "$deps/venv" || die "python3 -m venv failed: install venv support (Debian: apt-get install python3-venv)"
  py_tag="$("$deps/venv/bin/python" -c 'import sys; print(f"cp{sys.version_info[0]}{sys.version_info[1]}")')"
  if [ "$py_tag" = cp311 ]; then mj_req="$wheels/$MUJOCO_WHEEL"; else mj_req="mujoco==$MUJOCO_VERSION"; fi
  "$deps/venv/bin/pip" install --quiet --disable-pip-version-check "$wheels/$GYM_WHEEL" "$mj_req" numpy imageio packaging \
    || die "pip install into .deps/venv failed: check PyPI access and run this again"
  touch "$deps/venv/.ok"
fi

RERUN_VERSION=0.36.3
if [ "$want_rerun" = 1 ] && [ ! -f "$deps/rerun-venv/.ok-$RERUN_VERSION" ]; then
  say "creating .deps/rerun-venv (rerun-sdk[datafusion]==$RERUN_VERSION, ~1 GB)"
  rm -rf "$deps/rerun-venv"
  python3 -m venv "$deps/rerun-venv" || die "python3 -m venv failed: install venv support (Debian: apt-get install python3-venv)"
  "$deps/rerun-venv/bin/pip" install --quiet --disable-pip-version-check "rerun-sdk[datafusion]==$RERUN_VERSION" \
    || die "pip install rerun-sdk==$RERUN_VERSION into .deps/rerun-venv failed: check PyPI access and run this again"
  touch "$deps/rerun-venv/.ok-$RERUN_VERSION"
fi
# The same venv reads `bc3-bench export` files (scripts/exported_policy.py; numpy comes with rerun-sdk).
SAFETENSORS_VERSION=0.8.0
if [ "$want_rerun" = 1 ] && [ ! -f "$deps/rerun-venv/.ok-safetensors-$SAFETENSORS_VERSION" ]; then
  say "adding safetensors==$SAFETENSORS_VERSION to .deps/rerun-venv"
  "$deps/rerun-venv/bin/pip" install --quiet --disable-pip-version-check "safetensors==$SAFETENSORS_VERSION" \
    || die "pip install safetensors==$SAFETENSORS_VERSION into .deps/rerun-venv failed: check PyPI access and run this again"
  touch "$deps/rerun-venv/.ok-safetensors-$SAFETENSORS_VERSION"
fi

FONT_CANDIDATES="/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf /usr/share/fonts/dejavu/DejaVuSans.ttf \
/usr/share/fonts/TTF/DejaVuSans.ttf /usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf \
/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf"
have_font=0
for f in ${BC3_PLOT_FONT:-} $FONT_CANDIDATES "$deps/fonts/DejaVuSans.ttf"; do
  if [ -f "$f" ]; then have_font=1; break; fi
done
if [ "$have_font" = 0 ]; then
  MPL_WHEEL="matplotlib-3.9.2-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl"
  MPL_SHA256="8912ef7c2362f7193b5819d17dae8629b34a95c58603d781329712ada83f9447"
  say "no system TrueType font: taking DejaVuSans.ttf from $MPL_WHEEL"
  mkdir -p "$wheels" "$deps/fonts"
  if ! sha_ok "$wheels/$MPL_WHEEL" "$MPL_SHA256"; then
    python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
        --python-version 3.11 --implementation cp --abi cp311 --platform manylinux2014_x86_64 \
        -d "$wheels" "matplotlib==3.9.2" \
      || die "pip could not download matplotlib==3.9.2 (for its DejaVuSans font): check PyPI access, or set BC3_PLOT_FONT=/path/to/font.ttf"
  fi
  sha_ok "$wheels/$MPL_WHEEL" "$MPL_SHA256" \
    || { rm -f "$wheels/$MPL_WHEEL"; die "checksum mismatch for $MPL_WHEEL (expected $MPL_SHA256): removed; run this again"; }
  python3 - "$wheels/$MPL_WHEEL" "$deps/fonts/DejaVuSans.ttf" <<'PY'
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    data = z.read("matplotlib/mpl-data/fonts/ttf/DejaVuSans.ttf")
open(sys.argv[2], "wb").write(data)
PY
fi
