"""The README and docs/ as a reference: every number in the README's result tables is in the result file its row
names, every relative link resolves, and the sizes the project keeps to (docs/ under 5 MB with no code and no
checkpoint, a page 400 lines at most, the README 250)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
# a mean with its interval, as the tables print it: 71.6 [71.1, 72.2]
NUMBER = r"-?\d[\d,]*(?:\.\d+)?"
INTERVAL = re.compile(rf"({NUMBER}) \[({NUMBER}), ({NUMBER})\]")
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
Value = tuple[float, float]  # a printed number and half its last digit's unit
Triple = tuple[Value, Value, Value]


def printed(text: str) -> Value:
    plain = text.replace(",", "")
    decimals = len(plain.split(".")[1]) if "." in plain else 0
    return float(plain), 0.5 * 10.0**-decimals


def intervals(text: str) -> list[Triple]:
    return [tuple(printed(group) for group in match.groups()) for match in INTERVAL.finditer(text)]  # type: ignore[misc]


def json_intervals(node: object, found: list[Triple]) -> list[Triple]:
    """Every ``{"mean", "low", "high"}`` of a result file (an evaluation's metrics), exact."""
    if isinstance(node, dict):
        if all(isinstance(node.get(key), int | float) for key in ("mean", "low", "high")):
            found.append(tuple((float(node[key]), 0.0) for key in ("mean", "low", "high")))  # type: ignore[arg-type]
        for value in node.values():
            json_intervals(value, found)
    elif isinstance(node, list):
        for value in node:
            json_intervals(value, found)
    return found


def file_intervals(path: Path) -> list[Triple]:
    text = path.read_text()
    return json_intervals(json.loads(text), []) if path.suffix == ".json" else intervals(text)


def same(printed_here: Triple, there: Triple) -> bool:
    """Equal to the digits either side prints."""
    return all(abs(a - b) <= ta + tb + 1e-9 for (a, ta), (b, tb) in zip(printed_here, there, strict=True))


def table_rows(text: str) -> list[tuple[int, list[str]]]:
    rows = []
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("|") and not re.fullmatch(r"\|[-| :]+\|", line):
            rows.append((number, [cell.strip() for cell in line.strip().strip("|").split("|")]))
    return rows


def result_rows() -> list[tuple[int, list[str]]]:
    """The README's table rows that print a mean with its interval."""
    return [(number, cells) for number, cells in table_rows(README.read_text()) if intervals(" | ".join(cells[1:]))]


def test_the_readme_has_result_tables():
    assert len(result_rows()) >= 20


@pytest.mark.parametrize("number, cells", result_rows(), ids=lambda value: str(value)[:12])
def test_each_number_in_the_readmes_tables_is_in_the_result_file_its_row_names(number, cells):
    source = cells[-1]
    files = [README.parent / target for target in LINK.findall(source)]
    assert files and re.search(r"\b[0-9a-f]{7}\b", source), f"README line {number}: no result file and commit"
    found = [triple for path in files for triple in file_intervals(path)]
    for triple in intervals(" | ".join(cells[1:-1]).replace("*", "")):
        shown = f"{triple[0][0]:g} [{triple[1][0]:g}, {triple[2][0]:g}]"
        assert any(same(triple, there) for there in found), f"README line {number}: {shown} is not in {source}"


def test_the_check_would_catch_a_changed_digit():
    here = intervals("71.6 [71.1, 72.2]")[0]
    assert same(here, ((71.63, 0.0), (71.08, 0.0), (72.24, 0.0)))
    assert not same(here, ((71.7, 0.0), (71.08, 0.0), (72.24, 0.0)))
    assert same(intervals("7.10 [6.1, 8]")[0], intervals("7.1 [6.12, 8.0]")[0])


def pages() -> list[Path]:
    return [README, *sorted(DOCS.rglob("*.md")), *sorted((ROOT / "zoo").rglob("*.md"))]


def test_every_relative_link_resolves():
    broken = [
        f"{page.relative_to(ROOT)}: {target}"
        for page in pages()
        for target in LINK.findall(page.read_text())
        if not target.startswith(("http://", "https://", "mailto:")) and not (page.parent / target).exists()
    ]
    assert not broken, broken


def test_docs_is_a_reference_not_a_store():
    files = [path for path in DOCS.rglob("*") if path.is_file()]
    assert sum(path.stat().st_size for path in files) < 5_000_000
    assert not [path for path in files if path.suffix in (".py", ".pt", ".pth", ".ckpt")]
    long = {
        str(page.relative_to(ROOT)): n for page in DOCS.rglob("*.md") if (n := len(page.read_text().splitlines())) > 400
    }
    assert not long, long
    assert len(README.read_text().splitlines()) <= 250
