"""The README's measured numbers come from result files: every section under "## Results" that
has a table names its result files (Markdown links to docs/results/... or bench/RESULTS.md), and
every number in its tables (but the first column, the row's name, and the paper's and the
targets' columns) appears in one of those files' Markdown."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?![\w])")
LINK = re.compile(r"\]\(((?:docs/results|bench)/[^)\s]+\.md)\)")


def result_sections() -> dict:
    """{title: text} of the "###" sections under "## Results"."""
    text = (ROOT / "README.md").read_text()
    results = text.split("\n## Results", 1)[1].split("\n## ", 1)[0]
    return {part.splitlines()[0].strip(): part
            for part in re.split(r"\n### ", results)[1:]}


def unsourced_numbers(section: str) -> tuple[list, list]:
    """(files the section names, numbers of its tables found in none of them)."""
    files = [f for f in LINK.findall(section) if (ROOT / f).exists()]
    known = {float(n) for f in files for n in NUMBER.findall((ROOT / f).read_text())}
    missing, header = [], None
    for line in section.splitlines():
        if not line.startswith("|") or line.startswith("|---"):
            if not line.startswith("|"):
                header = None          # a new table starts after text
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
            continue
        for head, cell in list(zip(header, cells))[1:]:
            if head.lower().startswith(("paper", "target")):
                continue
            missing += [n for n in NUMBER.findall(cell) if float(n) not in known]
    return files, missing


def tabled_sections() -> dict:
    return {t: s for t, s in result_sections().items()
            if any(line.startswith("|---") for line in s.splitlines())}


@pytest.mark.parametrize("title", sorted(tabled_sections()))
def test_every_number_of_a_results_table_is_in_the_files_it_names(title):
    files, missing = unsourced_numbers(tabled_sections()[title])
    assert files, f"section {title!r} names no result file"
    assert not missing, f"section {title!r}: {sorted(set(missing))} are in none of {files}"


def test_the_check_catches_a_number_without_a_file(tmp_path):
    section = ("Title\n[f](docs/results/sweep/aversion_sweep.md)\n\n| gamma | success |\n"
               "|---|---|\n| 0 | 9/10 |\n| 5 | 12345.6 |\n")
    files, missing = unsourced_numbers(section)
    assert files == ["docs/results/sweep/aversion_sweep.md"] and missing == ["12345.6"]
