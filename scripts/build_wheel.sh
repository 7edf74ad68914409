#!/usr/bin/env bash
# A wheel of the bc3 Python package that installs where Rust is not (a cluster node, a
# colleague's laptop): the extension built by maturin (as `pip install ./bc3-py` builds it), then
# stripped and retagged manylinux by auditwheel (from PyPI), which checks the glibc symbol
# versions it needs and names the oldest manylinux policy they allow (manylinux_2_35 when built
# on Debian 12; an older build image gives an older tag). libmujoco.so.3.17.0 is left out of the
# wheel on purpose: the `mujoco` wheel, a dependency, ships it and bc3 loads it from there.
#   scripts/build_wheel.sh [OUT_DIR]     (default dist/; prints the wheel's path last)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh" >/dev/null
out="$(realpath -m "${1:-$root/dist}")"
deps="$(realpath -m "$root/.deps")"
tools="$deps/wheel-tools-venv"
say() { printf 'build_wheel.sh: %s\n' "$*" >&2; }
if [ ! -x "$tools/bin/auditwheel" ]; then
  python3 -m venv "$tools"
  "$tools/bin/python" -m pip install --disable-pip-version-check --quiet "auditwheel==6.8.2" "patchelf==0.19.3.0"
fi
raw="$(mktemp -d)"
trap 'rm -rf "$raw"' EXIT
say "pip wheel ./bc3-py (maturin builds the extension)"
"$tools/bin/python" -m pip wheel --disable-pip-version-check --quiet --no-deps -w "$raw" "$root/bc3-py"
mkdir -p "$out"
say "auditwheel repair --strip (libmujoco.so.3.17.0 excluded: the mujoco wheel provides it)"
PATH="$tools/bin:$PATH" auditwheel repair --strip --exclude libmujoco.so.3.17.0 -w "$out" "$raw"/bc3-*.whl >&2
wheel="$(ls -t "$out"/bc3-*manylinux*.whl | head -n 1)"
say "wrote $wheel ($(du -h "$wheel" | cut -f1))"
echo "$wheel"
