#!/usr/bin/env bash
# Fresh-install check (issue 12): a new virtual environment, `pip install .` alone (no extras),
# then `shearband solve` on every case in cases/ and one sweep. Each command must exit 0 (solved)
# or 1 (did not converge), and print no traceback; so must relax, forces, simulate, fit, continue
# and converge on a shipped case. Prints the install time in seconds. Then a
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
# The other documented commands that a shipped case runs in seconds (bench and stability run
# minutes to hours: not here).
check "relax transient_3d" env -C "$work" "$work/venv/bin/shearband" relax "$cases/transient_3d.toml" \
    -o "$work/out/relax"
check "forces uniform_3d" env -C "$work" "$work/venv/bin/shearband" forces "$cases/uniform_3d.toml" \
    -o "$work/out/forces"
check "simulate uniform_3d" env -C "$work" "$work/venv/bin/shearband" simulate "$cases/uniform_3d.toml" \
    --duration 1e3 --seed 1 -o "$work/out/simulate"
printf 'r,V,sigma\n0,1,0.01\n1,0.5,0.01\n2,0.2,0.02\n' >"$work/measured.csv"
check "fit uniform_2d" env -C "$work" "$work/venv/bin/shearband" fit "$cases/uniform_2d.toml" \
    --data "$work/measured.csv" --free p0.value -o "$work/out/fit"
check "continue dilatancy_coupled_smoothed_2d" env -C "$work" "$work/venv/bin/shearband" continue \
    "$cases/dilatancy_coupled_smoothed_2d.toml" --param density.delta_phi --to 0.01 -o "$work/out/continue"
check "converge uniform_3d" env -C "$work" "$work/venv/bin/shearband" converge "$cases/uniform_3d.toml" \
    -o "$work/out/converge"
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
