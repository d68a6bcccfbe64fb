"""docs/cli.md says what the commands write: the work_precision.csv columns, the summary line."""

import os
import re

from shearband.bench._work_precision import points_csv

DOCS = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "docs", "cli.md")


def test_work_precision_columns_match_the_docs():
    """The docs listed scene, method, sweep, setting, status, error_A, error_V, error, ...: no
    value or success column, and error after error_V."""
    with open(DOCS) as fh:
        text = " ".join(fh.read().split())
    listed = re.search(r"work_precision\.csv` \(one row per run; columns `([^`]+)`", text)
    assert listed, "docs/cli.md no longer lists the work_precision.csv columns"
    header = points_csv([]).strip()
    assert [c.strip() for c in listed[1].split(",")] == header.split(",")


def test_the_summary_line_format_is_documented():
    with open(DOCS) as fh:
        assert "    shearband COMMAND: INPUT: STATUS; DETAILS -> OUTDIR\n" in fh.read()
