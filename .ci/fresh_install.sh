#!/usr/bin/env bash
# Fresh-install check (issue 12): a new virtual environment, `pip install .` alone (no extras),
# then `shearband solve` on every case in cases/ and one sweep. Each command must exit 0 (solved)
# or 1 (did not converge), and print no traceback. Prints the install time in seconds. Then a
# second venv with `pip install --no-deps .` (no numpy): `shearband solve` must print one line
# naming the missing package, exit 2, and write nothing.
#
# Usage: bash .ci/fresh_install.sh [PYTHON]   (PYTHON defaults to python; the venv and the
# outputs live in a temporary directory that is removed on exit). PIP_NO_CACHE_DIR=1 makes pip
# download every wheel, as on a fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${1:-python}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

"$python" -m venv "$work/venv"
start=$EPOCHREALTIME
"$work/venv/bin/python" -m pip install --quiet .
end=$EPOCHREALTIME
echo "fresh install: pip install . took $(awk "BEGIN { printf \"%.0f\", $end - $start }") s"

fail=0
check() {  # check LABEL COMMAND...: exit 0 or 1, and no traceback on stderr
    local label=$1 rc=0
    shift
    "$@" >"$work/out.txt" 2>"$work/err.txt" || rc=$?
    if [[ $rc -gt 1 ]] || grep -q "Traceback" "$work/err.txt"; then
        echo "FAIL $label: exit $rc"
        cat "$work/err.txt"
        fail=1
    else
        echo "ok   $label: exit $rc"
    fi
}

# Run from outside the source tree, so that `import shearband` is the installed package.
cases=$PWD/cases
for case in "$cases"/*.toml; do
    name=$(basename "$case" .toml)
    check "solve $name" env -C "$work" "$work/venv/bin/shearband" solve "$case" -o "$work/out/$name"
done
check "sweep dilatancy_prescribed_2d" env -C "$work" "$work/venv/bin/shearband" sweep \
    "$cases/sweeps/dilatancy_prescribed_2d.toml" -o "$work/out/d2.zarr" --no-progress
# The store is consolidated: xarray opens it with warnings as errors.
check "open d2.zarr, warnings as errors" "$work/venv/bin/python" -W error -c \
    "import sys, xarray; xarray.open_zarr(sys.argv[1]).load()" "$work/out/d2.zarr"

"$python" -m venv "$work/bare"
"$work/bare/bin/python" -m pip install --quiet --no-deps .
rc=0
env -C "$work" "$work/bare/bin/shearband" solve "$cases/uniform_3d.toml" -o "$work/bare_out" \
    >"$work/out.txt" 2>"$work/err.txt" || rc=$?
if [[ $rc -eq 2 && $(wc -l <"$work/err.txt") -eq 1 && ! -e $work/bare_out ]] \
        && grep -q "the package 'numpy' is not installed" "$work/err.txt"; then
    echo "ok   --no-deps: exit 2, $(cat "$work/err.txt")"
else
    echo "FAIL --no-deps: exit $rc"
    cat "$work/err.txt"
    fail=1
fi
exit $fail
