"""Hostile inputs (issue 12 item 2, issue 14, and the defects the fuzz tests found).

Each test here failed on the code before it: a traceback, a hang or a silent acceptance where a
one-line CaseFileError / DataFileError belongs.
"""

import os
import textwrap

import pytest

import shearband as sb
from shearband import CaseFileError
from shearband.cli import main
from shearband.errors import DataFileError
from shearband.study import load_sweep
from shearband.study._data import load_measured
from shearband.study._toml import dumps_toml
from transient_scene import TRANSIENT as TRANSIENT_SCENE

UNIFORM = """
[model]
dimension = 3
[p0]
law = "constant"
value = 0.9
"""

PRESCRIBED = """
[model]
dimension = 2
[p0]
law = "free_volume"
p0_ref = 0.7
phi_ref = 0.8
phi_max = 0.84
[density]
profile = "exponential"
phi_inf = 0.80
delta_phi = 0.02
length = 3.0
"""

TRANSIENT = TRANSIENT_SCENE + "t_end = 200.0\n"

P0_TABLE = """
[model]
dimension = 2
[p0]
law = "table"
file = "t.csv"
[density]
profile = "exponential"
phi_inf = 0.60
delta_phi = 0.02
length = 3.0
"""


def write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def refused(path, *words, key=None):
    """The CaseFileError of loading ``path``: one line, starting with the path, with ``words``."""
    with pytest.raises(CaseFileError) as info:
        sb.load_case(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path))
    for word in words:
        assert word in message
    if key is not None:
        assert info.value.key == key
    return message


# -- encodings and the size cap (issue 12 item 2) ----------------------------------------------

def test_a_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + textwrap.dedent(UNIFORM).encode())
    assert sb.load_case(path).model.p0.value == 0.9


@pytest.mark.parametrize("raw, byte, offset", [
    (b"[mo\xffdel]\n", "0xff", 3),
    ("[model]\n# caf\u00e9\n".encode("latin-1"), "0xe9", 13),
    ("[model]\n".encode("utf-16"), "0xff", 0),
    (b"\xef\xbb\xbf[m\xc3", "0xc3", 5),                   # a truncated sequence after a BOM
])
def test_text_that_is_not_utf8_names_the_byte(tmp_path, raw, byte, offset):
    path = tmp_path / "bad.toml"
    path.write_bytes(raw)
    message = refused(path)
    assert message == f"{path}: not UTF-8 text (byte {byte} at offset {offset})"


def test_dev_zero_is_refused_at_once(tmp_path):
    message = refused("/dev/zero", "larger than 67108864 bytes", "SHEARBAND_MAX_INPUT_BYTES")
    assert message.startswith("/dev/zero: ")
    (tmp_path / "case.toml").write_text(textwrap.dedent(P0_TABLE).replace('"t.csv"', '"/dev/zero"'))
    refused(tmp_path / "case.toml", "p0.file: '/dev/zero': larger than", key=None)


def test_the_size_cap_is_configurable(tmp_path, monkeypatch):
    path = write(tmp_path, UNIFORM)
    monkeypatch.setenv("SHEARBAND_MAX_INPUT_BYTES", "16")
    refused(path, "larger than 16 bytes, the size limit of a case file")
    monkeypatch.setenv("SHEARBAND_MAX_INPUT_BYTES", str(path.stat().st_size))
    assert sb.load_case(path).model.dimension == 3.0
    monkeypatch.setenv("SHEARBAND_MAX_INPUT_BYTES", "lots")
    with pytest.raises(CaseFileError, match="SHEARBAND_MAX_INPUT_BYTES = 'lots': expected a positive integer"):
        sb.load_case(path)


def test_tables_and_measured_data_share_the_reader(tmp_path):
    (tmp_path / "t.csv").write_bytes(b"phi,p0\n0.5,0.999\n0.7,0.9\xff\n")
    refused(write(tmp_path, P0_TABLE), "p0.file: 't.csv': not UTF-8 text (byte 0xff at offset 24)")
    (tmp_path / "t.csv").write_bytes(b"\xef\xbb\xbfphi,p0\n0.5,0.999\n0.7,0.9\n")
    assert sb.load_case(write(tmp_path, P0_TABLE)).model.p0.name == "table"
    data = tmp_path / "m.csv"
    data.write_bytes(b"r,V\n0,1\n1,\xfe0.5\n")
    with pytest.raises(DataFileError, match=r"m\.csv: not UTF-8 text \(byte 0xfe at offset 10\)$"):
        load_measured(data)
    data.write_bytes(b"\xef\xbb\xbfr,V\n0,1\n1,0.5\n")
    assert load_measured(data).V.tolist() == [1.0, 0.5]
    with pytest.raises(DataFileError, match="larger than"):
        load_measured("/dev/zero")


def test_a_field_beyond_the_csv_limit_is_refused(tmp_path):
    (tmp_path / "t.csv").write_text('phi,p0\n"' + "1" * 200_000 + '",0.5\n')
    refused(write(tmp_path, P0_TABLE), "p0.file", "expected a CSV file (field larger than field limit")
    data = tmp_path / "m.csv"
    data.write_text('r,V\n"' + "1" * 200_000 + '",0.5\n')
    with pytest.raises(DataFileError, match="not a CSV file"):
        load_measured(data)


def test_sweep_files_share_the_reader(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_bytes(b'base = "c.toml"\n[axes]\n"p0.value" = [0.5, 0.\xff]\n')
    with pytest.raises(CaseFileError, match=r"s\.toml: not UTF-8 text \(byte 0xff at offset 44\)"):
        load_sweep(sweep)
    write(tmp_path, UNIFORM, "c.toml")
    sweep.write_bytes(b'\xef\xbb\xbfbase = "c.toml"\n[axes]\n"p0.value" = [0.5, 0.6]\n[sweep]\nr = [0.0, 1.0]\n')
    assert load_sweep(sweep).shape == (2,)
    with pytest.raises(CaseFileError, match="larger than"):
        load_sweep("/dev/zero")


UNIFORM_2D = os.path.join(os.path.dirname(__file__), os.pardir, "cases", "uniform_2d.toml")


@pytest.mark.parametrize("argv", [
    ["solve", "{file}"], ["forces", "{file}"], ["sweep", "{file}"], ["relax", "{file}"], ["converge", "{file}"],
    ["simulate", "{file}", "--duration", "10", "--seed", "1"],
    ["continue", "{file}", "--param", "density.delta_phi", "--to", "0.01"],
    ["fit", "{file}", "--data", "{good_csv}", "--free", "p0.value"],
    ["fit", UNIFORM_2D, "--data", "{file}", "--free", "p0.value"],
], ids=lambda argv: "-".join(a for a in argv if not a.startswith(("{", "/", "-"))))
def test_the_cli_refuses_bad_text_in_one_line_and_writes_nothing(tmp_path, capsys, argv):
    """Every command that reads a case, sweep or CSV file: a file that is not UTF-8 (and one
    over the size cap, and one whose name holds line breaks) is exit 2, one line naming it (the
    breaks escaped), nothing written."""
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[model]\n")
    broken_name = tmp_path / "ba\nd\u2028.toml"
    broken_name.write_bytes(b"\xff\xfe[model]\n")
    good_csv = tmp_path / "m.csv"
    good_csv.write_text("r,V\n0,1\n1,0.5\n")
    out = tmp_path / "out"
    for path in (bad, "/dev/zero", broken_name):
        args = [a.format(file=path, good_csv=good_csv) for a in argv]
        code = main([*args, "-o", str(out)])
        err = capsys.readouterr().err
        assert code == 2
        shown = str(path).replace("\n", "\\n").replace("\u2028", "\\u2028")
        assert len(err.splitlines()) == 1 and err.endswith("\n"), err
        assert err.startswith(f"shearband {argv[0]}: error: {shown}: ")
        assert not out.exists()


# -- numbers, nesting and sizes (issue 14) -----------------------------------------------------

@pytest.mark.parametrize("key, line", [
    ("model.dimension", "dimension = 1" + "0" * 400),
    ("density.length", "length = 1" + "0" * 400),
    ("density.phi_inf", "phi_inf = -1" + "0" * 400),
])
def test_integers_beyond_the_float_range_are_refused(tmp_path, key, line):
    name = key.split(".")[1]
    text = "\n".join(line if row.startswith(f"{name} =") else row for row in textwrap.dedent(PRESCRIBED).split("\n"))
    refused(write(tmp_path, text), f"{key}: an integer of 401 digits: expected", key=key)


def test_integers_too_long_for_python_are_refused(tmp_path):
    refused(write(tmp_path, UNIFORM.replace("dimension = 3", "dimension = " + "1" * 5000)),
            "not valid TOML: Exceeds the limit (4300 digits)")


def test_deep_nesting_is_refused(tmp_path):
    deep = "[" * 5000 + '"flat"' + "]" * 5000
    refused(write(tmp_path, UNIFORM.replace("dimension = 3", "dimension = 3\nkernel = " + deep)),
            "not valid TOML: arrays or tables nested too deeply")
    kernel: object = "flat"
    for _ in range(5000):
        kernel = [kernel]
    with pytest.raises(CaseFileError, match=r"^mem: model\.kernel: nested more than 16 levels deep"):
        sb.parse_case({"model": {"dimension": 3, "kernel": kernel}, "p0": {"law": "constant", "value": 0.9}},
                      source="mem", base_dir=None)


@pytest.mark.parametrize("radius", ["1e308", "1e13", "inf", "nan", "-1.0"])
def test_output_radii_are_range_checked(tmp_path, radius):
    refused(write(tmp_path, UNIFORM + f"[output]\nr = [0.0, {radius}]\n"), "output.r",
            "radii in [0, 1e+12]", key="output.r")
    refused(write(tmp_path, UNIFORM + f"[output]\nr_max = {radius}\n"), "output.r_max", key="output.r_max")


def test_the_largest_output_radius_plots(tmp_path, capsys):
    path = write(tmp_path, UNIFORM + "[output]\nr = [0.0, 1.0, 1e12]\n")
    assert main(["solve", str(path), "-o", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "profile.png").is_file()


@pytest.mark.parametrize("n, csv_size, memory", [(10**9, "79.2 GiB", "466 GiB"), (10**7, "811 MiB", "4.66 GiB")])
def test_output_points_are_limited_with_the_estimate(tmp_path, n, csv_size, memory):
    message = refused(write(tmp_path, UNIFORM + f"[output]\nn_points = {n}\n"), key="output.n_points")
    assert (f"output.n_points: {n} points would write about {csv_size} of profile.csv and need about "
            f"{memory} of memory; the limit is output.max_points = 1000000 (raise it in [output])") in message
    case = sb.load_case(write(tmp_path, UNIFORM + f"[output]\nn_points = {n}\nmax_points = {n}\n"))
    assert case.output.n_points == n
    refused(write(tmp_path, UNIFORM + f"[output]\nr = {[0.0] * 3}\nmax_points = 2\n"), "output.r: 3 points")


def test_a_long_list_of_radii_is_counted_before_its_values_are_checked(tmp_path):
    """Found by the fuzzing: a list of radii over the limit was checked value by value first (a
    pass over 10^7 values, then a message about a bad value); the count comes first now."""
    message = refused(write(tmp_path, UNIFORM + f"[output]\nr = {[-1.0] * 3}\nmax_points = 2\n"),
                      key="output.r")
    assert message.startswith(f"{tmp_path / 'case.toml'}: output.r: 3 points would write about ")
    assert message.endswith("the limit is output.max_points = 2 (raise it in [output])")


def test_a_point_count_beyond_the_float_range_reads_as_a_sentence(tmp_path):
    """It read 'an integer of 401 digits points would write about more than 2^100 bytes'."""
    refused(write(tmp_path, UNIFORM + f"[output]\nn_points = {10**400}\n"),
            "output.n_points: about 10^400 points would write more than 2^100 bytes of profile.csv "
            "and need more than 2^100 bytes of memory; the limit is output.max_points")


def test_transient_cells_are_limited_by_the_memory_budget(tmp_path):
    message = refused(write(tmp_path, TRANSIENT + "cells = 100000\n"), key="transient.cells")
    assert ("the transient scene on 100000 cells with 11 snapshots needs about 596 GiB of memory by "
            "estimate; the limit is solver.max_memory = 4 GiB") in message
    case = sb.load_case(write(tmp_path, TRANSIENT + "cells = 100000\n[solver]\nmax_memory = 600\n"))
    assert case.transient.cells == 100000 and case.solver.max_memory == 600.0
    refused(write(tmp_path, TRANSIENT + f"n_snapshots = {10**400}\n"), "with about 10^400 snapshots needs "
            "more than 2^100 bytes of memory")


def test_quadrature_nodes_are_limited_by_the_memory_budget(tmp_path):
    options = '[solver]\nmethod = "quadrature"\noptions = { nodes = 1048577 }\n'
    message = refused(write(tmp_path, PRESCRIBED + options), key="solver.options")
    assert ("method 'quadrature' with {'nodes': 1048577} needs about 64 TiB of memory by estimate; "
            "the limit is solver.max_memory = 4 GiB") in message
    case = sb.load_case(write(tmp_path, PRESCRIBED + options + "max_memory = 1e5\n"))
    assert case.solver.options == {"nodes": 1048577}
    coupled = TRANSIENT.split("[transient]")[0]
    refused(write(tmp_path, coupled + '[solver]\nmethod = "pypde"\noptions = { max_cells = 100000 }\n'),
            "method 'pypde'", "needs about 596 GiB")


def test_unknown_options_list_only_real_options(tmp_path):
    text = PRESCRIBED + '[solver]\nmethod = "quadrature"\noptions = { name = "x" }\n'
    message = refused(write(tmp_path, text), key="solver.options")
    assert message.endswith("unknown option 'name' for method 'quadrature'; it takes: nodes, max_nodes, kernel_nodes")
    message = refused(write(tmp_path, UNIFORM + '[solver]\nmethod = "analytic"\noptions = { order = 2 }\n'))
    assert message.endswith("unknown option 'order' for method 'analytic'; it takes: no options")


@pytest.mark.parametrize("method, option, expected", [
    ("quadrature", "nodes = 65.0", "quadrature: nodes = 65.0: expected an integer"),
    ("quadrature", 'nodes = "65"', "quadrature: nodes = '65': expected an integer"),
    ("quadrature", "nodes = true", "quadrature: nodes = True: expected an integer"),
    ("quadrature", f"max_nodes = {2**64 + 1}", "expected an integer below 2^63"),
    ("scipy_ivp", "method = 3", "scipy_ivp: method = 3: expected a string"),
    ("picard", 'damping = "0.5"', "picard: damping = '0.5': expected a finite number"),
    ("pypde", "max_time = inf", "pypde: max_time = inf: expected a finite number"),
    ("pypde", f"max_time = 1{'0' * 400}", "expected a finite number"),
])
def test_option_types_come_from_the_solver_fields(tmp_path, method, option, expected):
    base = UNIFORM if method == "analytic" else (TRANSIENT.split("[transient]")[0] if method in ("picard", "pypde")
                                                 else PRESCRIBED)
    message = refused(write(tmp_path, base + f'[solver]\nmethod = "{method}"\noptions = {{ {option} }}\n'),
                      key="solver.options")
    assert message.endswith(expected)


def test_option_types_are_checked_by_make_solver_too():
    with pytest.raises(CaseFileError, match=r"solver\.options: quadrature: nodes = 65\.0: expected an integer"):
        sb.solve(sb.parse_case(_doc(PRESCRIBED), source="x", base_dir=None), method="quadrature",
                 options={"nodes": 65.0})


def _doc(text):
    import tomllib
    return tomllib.loads(textwrap.dedent(text))


# -- defects the fuzz tests found -------------------------------------------------------------

@pytest.mark.parametrize("axis, words", [
    ("{ logspace = [9007199254740993, 1e7, 11] }", "values within the float range"),
    ("{ logspace = [0, 400, 3] }", "values within the float range"),
    (f"{{ linspace = [0, 1{'0' * 400}, 3] }}", "finite numbers a, b"),
    ("{ linspace = [0, 0, 9223372036854775808] }", "raise max_points"),
    ("{ linspace = [0.0, 0.01, 1000000000] }", "raise max_points"),
    (f"[0.01, 1{'0' * 400}]", "numbers within the float range"),
])
def test_sweep_axes_out_of_range_are_refused(tmp_path, axis, words):
    write(tmp_path, PRESCRIBED, "c.toml")
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'base = "c.toml"\n[axes]\n"density.delta_phi" = {axis}\n'
                     '[sweep]\nr = [0.0, 1.0]\n')
    with pytest.raises(CaseFileError) as info:
        load_sweep(sweep)
    assert words in str(info.value) and "axes.'density.delta_phi'" in str(info.value)


def test_sweep_radii_beyond_the_float_range_are_refused(tmp_path):
    write(tmp_path, PRESCRIBED, "c.toml")
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'base = "c.toml"\n[axes]\n"density.delta_phi" = [0.01]\n[sweep]\nr = [0, 1{"0" * 400}]\n')
    with pytest.raises(CaseFileError, match=r"sweep\.r: .*expected a list of radii"):
        load_sweep(sweep)


@pytest.mark.parametrize("text", ["\U0001f600", "caf\u00e9", "tab\there", 'q"\\', "\x7f\x00"])
def test_written_toml_reads_back(text):
    import tomllib
    data = {"p0": {"file": text, text: 1}}
    assert tomllib.loads(dumps_toml(data)) == data


def test_an_explicit_method_that_cannot_solve_the_case_is_refused_on_load(tmp_path):
    text = TRANSIENT.split("[transient]")[0] + '[solver]\nmethod = "quadrature"\n'
    refused(write(tmp_path, text), "solver.method: 'quadrature' cannot solve this case: the 'coupled' density "
            "is not a prescribed profile", key="solver.method")


@pytest.mark.parametrize("base", ["x\ny.toml", "\x1e", "a\u2028b"])
def test_a_sweep_base_that_breaks_lines_is_quoted_in_one_line(tmp_path, base):
    """Found by the slow fuzz run: the path looked for was printed raw, so a base name with a
    line separator in it split the message."""
    sweep = tmp_path / "s.toml"
    sweep.write_text(dumps_toml({"base": base, "axes": {"density.delta_phi": [0.01]}}))
    with pytest.raises(CaseFileError) as info:
        load_sweep(sweep)
    message = str(info.value)
    assert len(message.splitlines()) == 1
    assert message == (f"{sweep}: base: {base!r}: expected an existing case file "
                       f"(looked for {str(tmp_path / base)!r})")


def test_a_key_with_a_newline_is_quoted_in_one_line(tmp_path):
    message = refused(write(tmp_path, UNIFORM.replace("dimension = 3", 'dimension = 3\n"di\\nm" = 3')),
                      key="model.di\nm")
    assert "'model.di\\nm': unknown key" in message


def test_numpy_scalars_are_numbers_to_the_option_check():
    import numpy as np

    from shearband.solvers import make_solver
    assert make_solver("quadrature", {"nodes": np.int64(65)}).nodes == 65
    assert make_solver("picard", {"damping": np.float64(0.5)}).damping == 0.5
    with pytest.raises(TypeError, match="expected an integer"):
        make_solver("quadrature", {"nodes": np.bool_(True)})
