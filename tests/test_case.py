"""Case-file validation: every invalid input is a CaseFileError naming file, key and value."""

import textwrap

import pytest

import shearband as sb
from shearband import CaseFileError

GOOD = """
[model]
dimension = 3
kernel = "flat"
[p0]
law = "free_volume"
p0_ref = 0.99
phi_ref = 0.60
phi_max = 0.64
[density]
profile = "exponential"
phi_inf = 0.60
delta_phi = 0.02
length = 3.0
[solver]
method = "auto"
rtol = 1e-10
[output]
r_max = 30.0
n_points = 11
"""


def write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def edit(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


def test_good_case_loads(tmp_path):
    case = sb.load_case(write(tmp_path, GOOD))
    assert case.model.dimension == 3.0
    assert case.model.density.length == 3.0
    assert case.output.n_points == 11


@pytest.mark.parametrize(
    "old, new, key, words",
    [
        ('kernel = "flat"', 'kernal = "flat"', "model.kernal", "did you mean 'kernel'"),
        ('kernel = "flat"', 'kernel = "hemi"', "model.kernel", "hemisphere"),
        ("dimension = 3", "dimension = 1.0", "model.dimension", "> 1"),
        ("dimension = 3", 'dimension = "3"', "model.dimension", "'3'"),
        ("dimension = 3", "dimension = true", "model.dimension", "True"),
        ("p0_ref = 0.99", "p0_ref = 1.2", "p0.p0_ref", "(0, 1)"),
        ("p0_ref = 0.99", "p0_ref = 0.0", "p0.p0_ref", "(0, 1)"),
        ("phi_ref = 0.60", "phi_ref = 0.70", "p0.phi_ref", "phi_max"),
        ("phi_max = 0.64", "phi_max = 0.59", "p0.phi_ref", "phi_max = 0.59"),
        ("phi_inf = 0.60", "phi_inf = 0.65", "density", "phi_max"),   # phi >= phi_max
        ('profile = "exponential"', 'profile = "expo"', "density.profile", "exponential"),
        ("length = 3.0", "length = -1.0", "density.length", "> 0"),
        ("length = 3.0", "lenght = 3.0", "density.lenght", "did you mean 'length'"),
        ("delta_phi = 0.02", "delta_phi = 0.7", "density.delta_phi", "phi_inf"),
        ('method = "auto"', 'method = "quadratur"', "solver.method", "did you mean 'quadrature'"),
        ("rtol = 1e-10", "rtol = 0.0", "solver.rtol", "(0, 1)"),
        ("rtol = 1e-10", "rtol = 2.0", "solver.rtol", "(0, 1)"),
        ("n_points = 11", "n_points = 1", "output.n_points", ">= 2"),
        ("n_points = 11", "n_points = 11\nr = [0.0, 1.0]", "output.r", "not both"),
        ("[output]", "[outputs]", "outputs", "did you mean 'output'"),
        ("law = \"free_volume\"", "law = \"constant\"", "p0.p0_ref", "law 'constant'"),
    ],
)
def test_invalid_values_name_the_key(tmp_path, old, new, key, words):
    path = write(tmp_path, edit(GOOD, old, new))
    with pytest.raises(CaseFileError) as info:
        sb.load_case(path)
    message = str(info.value)
    assert str(path) in message
    assert f"{key}:" in message
    assert words in message
    assert "\n" not in message
    assert info.value.key == key


def test_missing_required_key(tmp_path):
    with pytest.raises(CaseFileError, match=r"density\.length: missing"):
        sb.load_case(write(tmp_path, edit(GOOD, "length = 3.0", "")))


def test_unknown_solver_option(tmp_path):
    text = edit(GOOD, 'method = "auto"', 'method = "quadrature"\noptions = { max_nodez = 65 }')
    with pytest.raises(CaseFileError, match=r"solver\.options: .*unknown option 'max_nodez'.*did you mean 'max_nodes'"):
        sb.load_case(write(tmp_path, text))


def test_good_solver_options_are_used(tmp_path):
    text = edit(GOOD, 'method = "auto"', 'method = "quadrature"\noptions = { nodes = 129 }')
    sol = sb.solve(sb.load_case(write(tmp_path, text)))
    assert sol.stats.nodes == 129


def test_bad_toml_and_missing_file(tmp_path):
    with pytest.raises(CaseFileError, match="not valid TOML"):
        sb.load_case(write(tmp_path, "[model\n"))
    with pytest.raises(CaseFileError, match="cannot read"):
        sb.load_case(tmp_path / "nope.toml")


DENSITY_TABLE = """
[model]
dimension = 2
[p0]
law = "free_volume"
p0_ref = 0.7
phi_ref = 0.8
phi_max = 0.84
[density]
profile = "table"
file = "phi.csv"
"""

P0_TABLE = """
[model]
dimension = 2
[p0]
law = "table"
file = "p0.csv"
[density]
profile = "exponential"
phi_inf = 0.60
delta_phi = 0.02
length = 3.0
"""


@pytest.mark.parametrize(
    "table, words",
    [
        ("r,phi\n0,0.78\n1,0.79\n1,0.80\n", "strictly increasing (row 4"),
        ("r,phi\n0,0.78\n2,0.79\n1,0.80\n", "strictly increasing (row 4"),
        ("r,phi\n0,0.78\n1,nan\n", "finite numbers (row 3, column phi: 'nan')"),
        ("r,phi\n0,0.78\n1,x\n", "finite numbers (row 3, column phi: 'x')"),
        ("r,phi\n1,0.78\n2,0.8\n", "r = 0"),
        ("radius,phi\n0,0.78\n1,0.8\n", "header line 'r,phi'"),
        ("r,phi\n0,0.78\n", "at least 2 data rows"),
        ("r,phi\n0,0.78,1\n1,0.8\n", "2 columns in every row (row 2 has 3)"),
        ("r,phi\n0,0.78\n1,0.85\n", "phi_max"),
    ],
)
def test_density_table_errors(tmp_path, table, words):
    (tmp_path / "phi.csv").write_text(table)
    with pytest.raises(CaseFileError) as info:
        sb.load_case(write(tmp_path, DENSITY_TABLE))
    assert words in str(info.value)
    assert "phi.csv" in str(info.value) or "density" in str(info.value)


def test_p0_table_range_and_values(tmp_path):
    (tmp_path / "p0.csv").write_text("phi,p0\n0.5,0.999\n0.6,0.99\n0.7,0.9\n")
    case = sb.load_case(write(tmp_path, P0_TABLE))
    assert case.model.p0.name == "table"
    (tmp_path / "p0.csv").write_text("phi,p0\n0.59,0.999\n0.6,0.99\n")
    with pytest.raises(CaseFileError, match=r"density: phi spans \[0.58, 0.6\] but the 'table' p0 law"):
        sb.load_case(write(tmp_path, P0_TABLE))
    (tmp_path / "p0.csv").write_text("phi,p0\n0.5,0.999\n0.7,1.0\n")
    with pytest.raises(CaseFileError, match=r"p0 in \(0, 1\) in every row \(row 3"):
        sb.load_case(write(tmp_path, P0_TABLE))


def test_table_paths_are_relative_to_the_case_file(tmp_path, monkeypatch):
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "phi.csv").write_text("r,phi\n0,0.78\n2,0.795\n5,0.8\n")
    path = write(sub, DENSITY_TABLE)
    monkeypatch.chdir(tmp_path)
    # PCHIP is only C^1 at its knots: the quadrature converges algebraically there.
    sol = sb.solve(sb.load_case(path), rtol=1e-6)
    assert sol.method == "quadrature" and sol.success
    assert sol.phi[0] == pytest.approx(0.78)


def test_with_values_revalidates(tmp_path):
    case = sb.load_case(write(tmp_path, GOOD))
    assert case.with_values({"density.delta_phi": 0.01}).model.density.delta_phi == 0.01
    with pytest.raises(CaseFileError, match=r"density\.delta_phi"):
        case.with_values({"density.delta_phi": "big"})


def test_api_overrides_and_auto_reason(tmp_path):
    case = sb.load_case(write(tmp_path, GOOD))
    sol = sb.solve(case)
    assert sol.method == "quadrature" and "prescribed" in sol.method_reason
    with pytest.raises(CaseFileError, match="cannot solve this case"):
        sb.solve(case, method="analytic")
    with pytest.raises(CaseFileError, match="rtol"):
        sb.solve(case, rtol=-1.0)
    assert sb.solve(case, rtol=1e-6).error_estimate <= 1e-6


def test_constant_law_needs_no_density(tmp_path):
    text = "[model]\ndimension = 2\n[p0]\nlaw = \"constant\"\nvalue = 0.5\n"
    sol = sb.solve(sb.load_case(write(tmp_path, text)))
    assert sol.method == "analytic"
    assert sol.A == pytest.approx(-__import__("math").log(0.5), rel=1e-15)


def test_non_convergence_raises_or_returns(tmp_path):
    text = edit(GOOD, 'method = "auto"', 'method = "quadrature"\noptions = { max_nodes = 33 }')
    text = edit(text, "rtol = 1e-10", "rtol = 1e-14")
    case = sb.load_case(write(tmp_path, text))
    with pytest.raises(sb.ConvergenceError) as info:
        sb.solve(case)
    assert info.value.solution.status is sb.Status.max_refinements
    sol = sb.solve(case, throw=False)
    assert not sol.success and "33 nodes" in sol.message
