"""What the package's own text says: no measured figure or issue number inside klperbench/ and conf/
(figures live in benchmarks/README.md and the docs, which the code may link), and every reference to a
file of the repository, or to a section of one, names something that exists."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TREES = ("klperbench", "conf", "hydra_plugins")
# The levels the statistics are defined at (95% intervals, 80% power, 5% tests, quartiles), which are
# definitions, not measurements.
LEVELS = {"2.5", "5", "10", "20", "25", "50", "75", "80", "90", "95", "97.5", "100"}
ISSUE = re.compile(r"\bissues? \d+|\bissue \d+'s|#\d{2,}\b", re.IGNORECASE)
RATIO = re.compile(r"(?<![\w.])\d+(\.\d+)?(-\d+(\.\d+)?)?x(?![\w])")
PERCENT = re.compile(r"(?<![\w.])(\d+(?:\.\d+)?)\s?%")
# A file of the repository, then optionally the section: `docs/goals.md`, `benchmarks/README.md, "Threads"`.
REFERENCE = re.compile(
    r"(?<![\w/.])((?:README|docs/[\w/.-]*\w|benchmarks/[\w/.-]*\w|tests/[\w/.-]*\w|examples/[\w/.-]*\w)(?:\.md|\.py|\.yaml)?)"
    r"(?:, \"([^\"]+)\"|, \\\"([^\"\\]+)\\\")?"
)


def package_lines():
    for tree in TREES:
        for path in sorted((ROOT / tree).rglob("*")):
            if path.suffix in (".py", ".yaml") and "__pycache__" not in path.parts:
                for n, line in enumerate(path.read_text().splitlines(), 1):
                    yield f"{path.relative_to(ROOT)}:{n}", line


def figures(line: str) -> list[str]:
    found = [m.group(0) for m in ISSUE.finditer(line)] + [m.group(0) for m in RATIO.finditer(line)]
    return found + [m.group(0) for m in PERCENT.finditer(line) if m.group(1) not in LEVELS]


def test_the_rules_catch_what_they_are_for():
    assert figures("in 99.8% of updates (issue 39)") == ["issue 39", "99.8%"]
    assert figures("about 1.3x one job; 150-1100x faster") == ["1.3x", "150-1100x"]
    assert figures("a 95% interval at 80% power, N x b states, 0x1f, 8x8, 3.5x slower") == ["3.5x"]
    assert missing('benchmarks/README.md, "Threads" and docs/goals.md') == []
    assert missing('README, "Clusters"') == ['README, "Clusters": README.md has no section "Clusters"']
    assert missing("docs/no_such_page.md") == ["docs/no_such_page.md: no such file"]


def test_no_measured_figure_or_issue_number_in_the_package():
    bad = [f"{where}: {', '.join(found)}" for where, line in package_lines() if (found := figures(line))]
    assert not bad, "figures belong in benchmarks/README.md or the docs:\n" + "\n".join(bad)


def sections(path: Path) -> list[str]:
    """The headings of a Markdown file and its bold paragraph labels (`**Threads.** ...`)."""
    text = path.read_text()
    return [m.strip() for m in re.findall(r"^#+ (.+)$", text, re.MULTILINE)] + re.findall(r"\*\*([^*]+)\*\*", text)


def missing(line: str) -> list[str]:
    out = []
    for m in REFERENCE.finditer(line):
        name, section = m.group(1), m.group(2) or m.group(3)
        path = ROOT / ("README.md" if name == "README" else name)
        if not path.exists():
            out.append(f"{name}: no such file")
        elif section and path.is_file() and not any(s.lower().startswith(section.lower()) for s in sections(path)):
            out.append(f'{name}, "{section}": {path.name} has no section "{section}"')
    return out


def test_every_reference_in_the_package_names_a_file_and_section_that_exist():
    bad = [f"{where}: {why}" for where, line in package_lines() for why in missing(line)]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", ["README", "README's"])
def test_the_readme_is_named_by_its_file(name):
    """`README.md` (a path a reader can open), not "the README": the reference test reads the former."""
    bare = [where for where, line in package_lines() if re.search(rf"\b{re.escape(name)}(?!\.md)(?![\w'])", line)]
    assert not bare, bare
