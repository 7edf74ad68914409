#!/usr/bin/env bash
# The Python package's tests (bc3-py/tests), as a user installs the package: a fresh venv
# (.deps/py-test-venv, made again on every run), one `pip install ./bc3-py[test]` (maturin builds
# the extension in the workspace's release profile; with CARGO_TARGET_DIR set, as .ci/run sets
# it, it reuses the crates the CLI build compiled), then pytest. scripts/test.sh runs this after
# its CPU stage; it also runs alone (extra arguments go to pytest, e.g. `-k parity`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/bootstrap.sh" >/dev/null
deps="$(realpath -m "$root/.deps")"
venv="$deps/py-test-venv"
say() { printf 'test_python.sh: %s\n' "$*" >&2; }
started=$(date +%s)
rm -rf "$venv"
python3 -m venv "$venv" || { say "python3 -m venv failed: install venv support (Debian: apt-get install python3-venv)"; exit 1; }
say "pip install ./bc3-py[test] (builds the extension)"
"$venv/bin/python" -m pip install --disable-pip-version-check --quiet "$root/bc3-py[test]"
installed=$(date +%s)
say "installed in $((installed - started)) s"
cd "$root/bc3-py"
export BC3_BENCH="${CARGO_TARGET_DIR:-$root/target}/release/bc3-bench"
# Out of the source tree, so that `import bc3` is the installed package.
"$venv/bin/python" -m pytest -q -p no:cacheprovider --rootdir "$root/bc3-py/tests" "$root/bc3-py/tests" "$@"
say "pytest took $(( $(date +%s) - installed )) s"
