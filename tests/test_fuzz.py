"""Fuzzing the input schema with hypothesis: case files, sweep files, CSV tables and the CLI.

Each property takes a shipped input (every case in ``cases/``, every sweep in ``cases/sweeps/``,
a valid table or measured profile) and breaks it: a key dropped or renamed, a value retyped
(NaN, +-inf, 0, negatives, 1e308, 10**400, strings, arrays and tables where numbers belong), a
table replaced, random bytes spliced in. Whatever comes out, the loader either raises its
one-line error (:class:`CaseFileError` / :class:`DataFileError`) or returns a valid object, and
a case it accepts solves to a :class:`Solution` with a status (``throw=False``). Nothing else
may escape, and every example runs under a hard time limit (SIGALRM), so a hang fails.

The command line runs on a sample of each kind (``solve`` on cases and tables, ``sweep`` on sweep
files, ``fit`` on measured profiles): exit 0, 1 or 2, no traceback, nothing written on exit 2,
and a sweep store that xarray opens with warnings as errors.

Both runs solve every case they accept, whatever method ``auto`` picks (JAX and py-pde ones
included). The default run is bounded (``derandomize=True``: the same examples every time; 100
per property, 20 CLI runs of cases, 10 of sweeps and 5 of each kind of table); the ``slow`` run
draws 1000 per property and 150, 100 and 3 x 40 CLI runs.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import signal
import tempfile
import tomllib
import warnings
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import shearband as sb
from shearband import CaseFileError
from shearband.cli import main
from shearband.errors import DataFileError
from shearband.study import load_sweep
from shearband.study._data import load_measured
from shearband.study._toml import dumps_toml

#: Text without lone surrogates (TOML cannot spell them; a few are spliced in as bytes instead).
TEXT = st.text(st.characters(exclude_categories=("Cs",)), max_size=12)
ROOT = Path(__file__).resolve().parent.parent
CASE_FILES = sorted((ROOT / "cases").glob("*.toml"))
SWEEP_FILES = sorted((ROOT / "cases" / "sweeps").glob("*.toml"))
CASE_DOCS = {p.name: tomllib.loads(p.read_text()) for p in CASE_FILES}
SWEEP_DOCS = {p.name: tomllib.loads(p.read_text()) for p in SWEEP_FILES}
#: Hard limit of one example (seconds): far above any cheap example, well below a hang.
TIME_LIMIT = 120

FEW = settings(max_examples=100, derandomize=True, deadline=timedelta(seconds=TIME_LIMIT),
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
MANY = settings(FEW, max_examples=1000)

NUMBERS = st.sampled_from([math.nan, math.inf, -math.inf, 0, 0.0, -0.0, -1, -1.5, 1e-308, 1e308, -1e308,
                           10**400, -(10**400), 2**63, 2**53 + 1, 1, 2, 3, 0.5, 1e9, 1e7])
HOSTILE = st.one_of(
    NUMBERS,
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.booleans(),
    TEXT,
    st.sampled_from(["", "3", "nan", "flat", "auto", "quadrature", "table", "coupled", "../x.csv", "/dev/zero"]),
    st.lists(NUMBERS, max_size=4),
    st.lists(st.lists(NUMBERS, max_size=2), max_size=2),
    st.dictionaries(TEXT, NUMBERS, max_size=3),
)


#: New names of a renamed key: any text, and a few a terminal or a log would break on.
NAMES = st.one_of(TEXT.filter(bool), st.sampled_from(["di\nm", "x\r", "\u2028", "\x1b[2J", "\x00", " ", "kernel "]))


def one_line(message: str) -> bool:
    """Whether ``message`` is one line for every reader (no \\n, \\r, \\u2028, form feed, ...)."""
    return len(message.splitlines()) == 1


@contextlib.contextmanager
def time_limit(seconds: int = TIME_LIMIT) -> Iterator[None]:
    """Fail (raise TimeoutError) if the block runs longer than ``seconds``: a hang is a defect."""
    def expire(signum: int, frame: Any) -> None:
        raise TimeoutError(f"an example ran longer than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def leaves(doc: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every key path of ``doc``, tables included (("solver",), ("solver", "rtol"), ...)."""
    out = []
    for key, value in doc.items():
        out.append((*prefix, key))
        if isinstance(value, dict):
            out.extend(leaves(value, (*prefix, key)))
    return out


def mutate(data: st.DataObject, doc: dict[str, Any], extra_keys: tuple[str, ...] = ()) -> dict[str, Any]:
    """``doc`` with one or two mutations: a key dropped, renamed or retyped, one added, or a value
    moved to a plausible neighbour (half of the documents get only those, so that many solve)."""
    doc = copy.deepcopy(doc)
    ops = ["drop", "rename", "retype", "retype", "add", "perturb", "perturb"]
    if data.draw(st.booleans(), label="plausible only"):
        ops = ["perturb"]
    for _ in range(data.draw(st.integers(1, 2), label="mutations")):
        paths = leaves(doc)
        op = data.draw(st.sampled_from(ops), label="op")
        if not paths or op == "add":
            where = data.draw(st.sampled_from([(), *[p for p in paths if isinstance(_get(doc, p), dict)]]),
                              label="table")
            key = data.draw(st.one_of(st.sampled_from([*extra_keys, "x", "n_points", "nodes", "max_memory", "file"]),
                                      NAMES), label="new key")
            table = _get(doc, where)
            table[key] = data.draw(HOSTILE, label="value")
            continue
        if op == "perturb":
            paths = [p for p in paths if not isinstance(_get(doc, p), dict)] or paths
        path = data.draw(st.sampled_from(paths), label="path")
        parent, key = _get(doc, path[:-1]), path[-1]
        if op == "perturb":
            parent[key] = data.draw(plausible(key, parent[key]), label="value")
        elif op == "drop":
            del parent[key]
        elif op == "rename":
            parent[data.draw(NAMES, label="new name")] = parent.pop(key)
        else:
            parent[key] = data.draw(HOSTILE, label="value")
    return doc


#: The choices of each string key: a plausible string is a sibling of the current value.
CHOICES = {
    "kernel": ["flat", "hemisphere", "uniform"],
    "method": ["auto", "analytic", "quadrature", "spectral", "picard", "scipy_bvp", "scipy_ivp", "diffrax",
               "pypde"],
    "profile": ["uniform", "exponential", "gaussian", "coupled", "table"],
    "law": ["constant", "free_volume", "table"],
}


def plausible(key: str, value: Any) -> st.SearchStrategy[Any]:
    """A value of the same kind near ``value``: a number scaled by 0.8-1.25 or shifted by up to
    10% of itself, a sibling choice for a string."""
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        return st.just(value)
    if isinstance(value, str):
        return st.sampled_from(CHOICES.get(key, [value]))
    scaled = st.floats(0.8, 1.25).map(lambda f: value * f)
    shifted = st.floats(-0.1, 0.1).map(lambda d: value + d * abs(value))
    near = st.one_of(scaled, shifted)
    if isinstance(value, int):
        return st.one_of(near.map(lambda v: max(round(v), -5)), st.integers(0, max(8, 2 * value + 8)))
    return near


def _get(doc: dict[str, Any], path: tuple[str, ...]) -> dict[str, Any]:
    for key in path:
        doc = doc[key]
    return doc


def text_of(data: st.DataObject, doc: dict[str, Any]) -> bytes:
    """The TOML bytes of ``doc``, sometimes with random bytes spliced in."""
    raw = dumps_toml(doc).encode()
    if data.draw(st.integers(0, 7), label="splice?") == 0:
        at = data.draw(st.integers(0, len(raw)), label="offset")
        cut = data.draw(st.integers(0, 8), label="cut")
        raw = raw[:at] + data.draw(st.binary(max_size=16), label="bytes") + raw[at + cut:]
    return raw


def check_case_file(path: Path) -> str:
    """Load the case at ``path``; solve what it accepts. Returns "refused" or "solved: STATUS"."""
    with time_limit():
        try:
            case = sb.load_case(path)
        except CaseFileError as exc:
            assert one_line(str(exc)) and str(exc).startswith(str(path))
            return "refused"
        solution = sb.solve(case, throw=False)
        assert isinstance(solution, sb.Solution) and isinstance(solution.status, sb.Status)
        assert solution.success == (solution.status is sb.Status.success)
        return f"solved: {solution.status.name}"


def case_property(data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(sorted(CASE_DOCS)), label="case")
    raw = text_of(data, mutate(data, CASE_DOCS[name], ("kernel", "smoothing", "r", "snapshots", "options")))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(raw)
        event(check_case_file(path))


@FEW
@given(data=st.data())
def test_mutated_cases_are_refused_or_solved(data):
    case_property(data)


@pytest.mark.slow
@MANY
@given(data=st.data())
def test_mutated_cases_are_refused_or_solved_many(data):
    case_property(data)


# -- CSV tables: p0.file, density.file and measured profiles -------------------------------------

P0_CASE = """[model]\ndimension = 2\n[p0]\nlaw = "table"\nfile = "t.csv"\n[density]\nprofile = "exponential"
phi_inf = 0.60\ndelta_phi = 0.02\nlength = 3.0\n"""
DENSITY_CASE = """[model]\ndimension = 2\n[p0]\nlaw = "free_volume"\np0_ref = 0.7\nphi_ref = 0.8
phi_max = 0.84\n[density]\nprofile = "table"\nfile = "t.csv"\n"""
TABLES = {
    "p0": (P0_CASE, ["phi", "p0"], [[0.5, 0.999], [0.6, 0.99], [0.7, 0.9]]),
    "density": (DENSITY_CASE, ["r", "phi"], [[0.0, 0.78], [2.0, 0.795], [5.0, 0.8]]),
    "measured": (None, ["r", "V", "sigma"], [[0.0, 1.0, 0.01], [1.0, 0.5, 0.01], [2.0, 0.2, 0.02]]),
}
CELLS = st.one_of(NUMBERS.map(repr), TEXT, st.sampled_from(["", " ", "#", "1e", "0x10", "\x00"]))


def csv_bytes(data: st.DataObject, header: list[str], rows: list[list[float]]) -> bytes:
    """A valid CSV with some cells, rows or the header broken, or random bytes spliced in."""
    table = [list(header), *[[repr(v) for v in row] for row in rows]]
    for _ in range(data.draw(st.integers(0, 3), label="edits")):
        i = data.draw(st.integers(0, len(table) - 1), label="row")
        op = data.draw(st.sampled_from(["cell", "cell", "drop row", "add cell", "swap rows"]), label="op")
        if op == "cell" and table[i]:
            table[i][data.draw(st.integers(0, len(table[i]) - 1))] = data.draw(CELLS, label="cell")
        elif op == "drop row":
            del table[i]
        elif op == "add cell":
            table[i].append(data.draw(CELLS, label="cell"))
        elif len(table) > 1:
            j = data.draw(st.integers(0, len(table) - 1))
            table[i], table[j] = table[j], table[i]
        if not table:
            break
    buffer = io.StringIO()
    for row in table:
        buffer.write(",".join(row) + "\n")
    raw = buffer.getvalue().encode("utf-8", "surrogatepass")
    if data.draw(st.integers(0, 3), label="splice?") == 0:
        at = data.draw(st.integers(0, len(raw)), label="offset")
        raw = raw[:at] + data.draw(st.binary(min_size=1, max_size=8), label="bytes") + raw[at:]
    return raw


def csv_property(data: st.DataObject) -> None:
    kind, raw = mutated_table(data)
    case_text = TABLES[kind][0]
    with tempfile.TemporaryDirectory() as tmp:
        table = Path(tmp) / "t.csv"
        table.write_bytes(raw)
        if case_text is None:
            with time_limit():
                try:
                    measured = load_measured(table)
                except DataFileError as exc:
                    assert one_line(str(exc)) and str(exc).startswith(str(table))
                    event("refused")
                    return
            event("loaded")
            assert measured.r.shape == measured.V.shape and measured.r.size >= 1
            return
        path = Path(tmp) / "case.toml"
        path.write_text(case_text)
        event(check_case_file(path))


def mutated_table(data: st.DataObject) -> tuple[str, bytes]:
    """A table kind ("p0", "density", "measured") and the bytes of a broken table of it."""
    kind = data.draw(st.sampled_from(sorted(TABLES)), label="table")
    _, header, rows = TABLES[kind]
    return kind, csv_bytes(data, header, rows)


@FEW
@given(data=st.data())
def test_mutated_tables_are_refused_or_used(data):
    csv_property(data)


@pytest.mark.slow
@MANY
@given(data=st.data())
def test_mutated_tables_are_refused_or_used_many(data):
    csv_property(data)


# -- sweep files ------------------------------------------------------------------------------

def axis_spec(data: st.DataObject) -> Any:
    """An axis specification: empty, huge, non-numeric, duplicate or plain wrong."""
    n = st.one_of(st.integers(-2, 12), st.sampled_from([10**7, 10**9, 2**63, 10**400]), NUMBERS)
    return data.draw(st.one_of(
        st.just([]),
        st.just({}),
        st.lists(HOSTILE, max_size=4),
        st.lists(NUMBERS, min_size=2, max_size=3).map(lambda v: v + v[:1]),  # a duplicate
        st.builds(lambda kind, a, b, k: {kind: [a, b, k]}, st.sampled_from(["linspace", "logspace", "range"]),
                  NUMBERS, NUMBERS, n),
        st.builds(lambda a, b, k: {"linspace": [a, b, k]}, st.floats(0.0, 0.05), st.floats(0.0, 0.05),
                  st.integers(1, 6)),
        HOSTILE,
    ), label="axis")


def mutated_sweep(data: st.DataObject, plausible_half: bool = False) -> tuple[str, bytes]:
    """A shipped sweep file's name and the bytes of a mutation of it. With ``plausible_half``,
    half of them are only cut small (:func:`small_sweep`) and perturbed, so that many run."""
    name = data.draw(st.sampled_from(sorted(SWEEP_DOCS)), label="sweep")
    doc = copy.deepcopy(SWEEP_DOCS[name])
    doc["base"] = str(ROOT / "cases" / "sweeps" / doc["base"])
    if plausible_half and data.draw(st.booleans(), label="small and plausible only"):
        doc = small_sweep(data, doc)
        if data.draw(st.booleans(), label="perturb?"):
            axis = data.draw(st.sampled_from(sorted(doc["axes"])), label="axis")
            values = doc["axes"][axis]
            if isinstance(values, list):
                i = data.draw(st.integers(0, len(values) - 1))
                values[i] = data.draw(plausible(axis.split(".")[-1], values[i]), label="value")
        return name, text_of(data, doc)
    axes = doc["axes"]
    for _ in range(data.draw(st.integers(1, 2), label="mutations")):
        op = data.draw(st.sampled_from(["axis", "axis", "new axis", "drop axis", "r", "batch", "base", "doc"]))
        key = data.draw(st.sampled_from(sorted(axes) or ["density.delta_phi"]), label="axis key")
        if op == "axis":
            axes[key] = axis_spec(data)
        elif op == "new axis":
            axes[data.draw(st.sampled_from(["density.length", "p0.p0_ref", "model.dimension", "output.r",
                                            "solver.rtol", "x", "density", "model.kernel"]))] = axis_spec(data)
        elif op == "drop axis" and axes:
            del axes[key]
        elif op == "r":
            doc.setdefault("sweep", {})["r"] = axis_spec(data)
        elif op == "batch":
            doc.setdefault("sweep", {})["batch_size"] = data.draw(HOSTILE)
        elif op == "base":
            doc["base"] = data.draw(HOSTILE)
        else:
            doc = mutate(data, doc)
            axes = doc.get("axes") if isinstance(doc.get("axes"), dict) else {}
    return name, text_of(data, doc)


def small_sweep(data: st.DataObject, doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with each axis cut to one to three of its values and the r grid to a few radii."""
    for key, spec in doc["axes"].items():
        if isinstance(spec, dict):
            kind, (a, b, n) = next(iter(spec.items()))
            spec = (np.logspace(a, b, n) if kind == "logspace" else np.linspace(a, b, n)).tolist()
        doc["axes"][key] = data.draw(st.lists(st.sampled_from(spec), min_size=1, max_size=3, unique=True),
                                     label=key)
    doc["sweep"]["r"] = {"linspace": [0.0, data.draw(st.sampled_from([5.0, 15.0, 40.0]), label="r_max"),
                                      data.draw(st.integers(2, 12), label="radii")]}
    return doc


def sweep_property(data: st.DataObject) -> None:
    name, raw = mutated_sweep(data)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(raw)
        with time_limit():
            try:
                sweep = load_sweep(path)
            except CaseFileError as exc:
                assert one_line(str(exc))
                event("refused")
                return
        event("validated")
        assert sweep.plan.group_of.size == sweep.size >= 1
        assert np.all(sweep.plan.phi_range[..., 0] <= sweep.plan.phi_range[..., 1])


@FEW
@given(data=st.data())
def test_mutated_sweeps_are_refused_or_validated(data):
    sweep_property(data)


@pytest.mark.slow
@MANY
@given(data=st.data())
def test_mutated_sweeps_are_refused_or_validated_many(data):
    sweep_property(data)


# -- the command line -------------------------------------------------------------------------

def run_cli(capsys: pytest.CaptureFixture[str], argv: list[str], out: Path) -> int:
    """Run ``shearband ARGV``: exit 0, 1 or 2, no traceback; on exit 2 one line and no ``out``."""
    capsys.readouterr()
    with time_limit():
        code = main(argv)
    err = capsys.readouterr().err
    event(f"{argv[0]}: exit {code}")
    assert code in (0, 1, 2)
    assert "Traceback" not in err
    if code == 2:
        assert not out.exists()
        assert one_line(err) and err.endswith("\n") and err.startswith(f"shearband {argv[0]}: error: ")
    return code


def cli_property(data: st.DataObject, capsys: pytest.CaptureFixture[str]) -> None:
    name = data.draw(st.sampled_from([n for n in sorted(CASE_DOCS) if "uniform" in n or "gaussian" in n
                                      or "exponential" in n]), label="case")
    raw = text_of(data, mutate(data, CASE_DOCS[name], ("n_points", "r", "options")))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(raw)
        out = Path(tmp) / "out"
        if run_cli(capsys, ["solve", str(path), "-o", str(out)], out) != 2:
            assert (out / "summary.json").is_file()


#: Most points a sampled sweep may have to be run by the command (a larger one is only validated).
CLI_SWEEP_POINTS = 300


def cli_sweep_property(data: st.DataObject, capsys: pytest.CaptureFixture[str]) -> None:
    name, raw = mutated_sweep(data, plausible_half=True)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(raw)
        with contextlib.suppress(CaseFileError), time_limit():
            if load_sweep(path).size > CLI_SWEEP_POINTS:
                event("sweep: validated, too large to run here")
                return
        out = Path(tmp) / "out.zarr"
        if run_cli(capsys, ["sweep", str(path), "-o", str(out), "--no-progress"], out) != 2:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # consolidated: no warning
                with xr.open_zarr(out) as ds:
                    assert bool(ds.done.all())


def cli_table_property(data: st.DataObject, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    _, header, rows = TABLES[kind]
    raw = csv_bytes(data, header, rows)
    with tempfile.TemporaryDirectory() as tmp:
        table = Path(tmp) / "t.csv"
        table.write_bytes(raw)
        out = Path(tmp) / "out"
        if kind == "measured":
            argv = ["fit", str(ROOT / "cases" / "uniform_2d.toml"), "--data", str(table), "--free", "p0.value",
                    "-o", str(out)]
            written = "fit.json"
        else:
            path = Path(tmp) / "case.toml"
            path.write_text(TABLES[kind][0])
            argv, written = ["solve", str(path), "-o", str(out)], "summary.json"
        if run_cli(capsys, argv, out) != 2:
            assert (out / written).is_file()


CLI = settings(FEW, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])


@settings(CLI, max_examples=20)
@given(data=st.data())
def test_cli_on_mutated_cases_exits_cleanly(data, capsys):
    cli_property(data, capsys)


@pytest.mark.slow
@settings(CLI, max_examples=150)
@given(data=st.data())
def test_cli_on_mutated_cases_exits_cleanly_many(data, capsys):
    cli_property(data, capsys)


@settings(CLI, max_examples=10)
@given(data=st.data())
def test_cli_on_mutated_sweeps_exits_cleanly(data, capsys):
    cli_sweep_property(data, capsys)


@pytest.mark.slow
@settings(CLI, max_examples=100)
@given(data=st.data())
def test_cli_on_mutated_sweeps_exits_cleanly_many(data, capsys):
    cli_sweep_property(data, capsys)


@pytest.mark.parametrize("kind", sorted(TABLES))
@settings(CLI, max_examples=5)
@given(data=st.data())
def test_cli_on_mutated_tables_exits_cleanly(data, capsys, kind):
    cli_table_property(data, capsys, kind)


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(TABLES))
@settings(CLI, max_examples=40)
@given(data=st.data())
def test_cli_on_mutated_tables_exits_cleanly_many(data, capsys, kind):
    cli_table_property(data, capsys, kind)


def test_time_limit_fails_a_hang():
    with pytest.raises(TimeoutError), time_limit(1):
        while True:
            os.getpid()
