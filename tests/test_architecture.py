"""docs/architecture.md's module map against the source tree: nothing missing, nothing stale."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "src" / "shearband"
#: The folders whose every file the map lists (the others are listed as one folder each).
LISTED_FILE_BY_FILE = ("_case", "solvers", "numerics")


def module_map() -> str:
    text = (ROOT / "docs" / "architecture.md").read_text()
    return re.search(r"```\nsrc/shearband/\n(.*?)```", text, re.S).group(1)


def test_every_module_and_folder_is_on_the_map():
    tree = module_map()
    top = {line.split()[0] for line in tree.splitlines() if re.match(r"  \S", line)}
    for path in PACKAGE.iterdir():
        if path.suffix == ".py":
            assert path.name in top, f"{path.name} is not on the module map"
        elif (path / "__init__.py").exists():
            assert f"{path.name}/" in top, f"{path.name}/ is not on the module map"
    for folder in LISTED_FILE_BY_FILE:
        for path in (PACKAGE / folder).glob("*.py"):
            if path.name != "__init__.py":
                assert re.search(rf"^    (\S+, )?{re.escape(path.name)}", tree, re.M), \
                    f"{folder}/{path.name} is not on the module map"


def test_every_file_on_the_map_exists():
    files = {p.name for p in PACKAGE.rglob("*.py")}
    named = set(re.findall(r"\b([_a-z]+\.py)\b", module_map()))
    assert named, "no file names found on the map"
    assert named <= files, f"on the map but not in the source: {sorted(named - files)}"


def test_solvers_holds_only_the_methods_their_interface_and_registry():
    from shearband.solvers import METHODS

    files = {p.stem for p in (PACKAGE / "solvers").glob("*.py")}
    assert files == {"__init__", "_base", "_registry"} | {f"_{name}" for name in METHODS}
    assert len(METHODS) == 8
