"""The documentation's links lead somewhere: every relative link in the repository's Markdown names a
file that exists, and every #anchor one of that file's headings (as GitHub makes anchors from them)."""

import re
from pathlib import Path

import pytest

from conftest import ROOT

LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.M | re.S)


def markdown_files() -> list[Path]:
    return sorted(p for p in ROOT.rglob("*.md") if not any(part.startswith(".") or part in ("outputs", "build")
                                                            for part in p.relative_to(ROOT).parts))


def anchor(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation other than '-' and '_' dropped, spaces
    to '-' (markup such as backticks dropped with it)."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = FENCE.sub("", path.read_text())
    return {anchor(m.group(1)) for m in re.finditer(r"^#{1,6} +(.+?) *#*$", text, re.M)}


def test_anchor_follows_githubs_rule():
    assert anchor("Clusters: SLURM (submitit) and Ray") == "clusters-slurm-submitit-and-ray"
    assert anchor("Runs that survive: checkpoints, resume, preemption") == "runs-that-survive-checkpoints-resume-preemption"
    assert anchor("`bf16` without AMX") == "bf16-without-amx"


def broken_links(page: Path) -> list[str]:
    broken = []
    for target in LINK.findall(FENCE.sub("", page.read_text())):
        if re.match(r"[a-z]+:", target):  # https:, mailto:: not checked offline
            continue
        file, _, fragment = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            broken.append(f"{target}: no file {dest.name}")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
            broken.append(f"{target}: no heading with anchor #{fragment} in {dest.name}")
    return broken


@pytest.mark.parametrize("page", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_anchor_resolves(page):
    assert broken_links(page) == []


def test_the_checker_finds_a_broken_file_and_a_broken_anchor(tmp_path):
    (tmp_path / "b.md").write_text("# B's page\n")
    (tmp_path / "a.md").write_text("# Title here\n\n[ok](#title-here) [gone](missing.md) [bad](#no-such) [b](b.md#bs-page) "
                                   "[b2](b.md#b-page) [web](https://example.org/x#y)\n```\n[in code](nowhere.md)\n```\n")
    assert broken_links(tmp_path / "a.md") == ["missing.md: no file missing.md", "#no-such: no heading with anchor #no-such in a.md",
                                               "b.md#b-page: no heading with anchor #b-page in b.md"]
