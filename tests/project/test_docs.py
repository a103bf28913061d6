"""The documentation's links lead somewhere: every relative link in the repository's Markdown names a
file that exists, and every #anchor one of that file's headings (as GitHub makes anchors from them)."""

import re
from html.parser import HTMLParser
from pathlib import Path

import pytest
from conftest import ROOT

LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.M | re.S)


def markdown_files() -> list[Path]:
    return sorted(
        p for p in ROOT.rglob("*.md") if not any(part.startswith(".") or part in ("outputs", "build") for part in p.relative_to(ROOT).parts)
    )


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
    (tmp_path / "a.md").write_text(
        "# Title here\n\n[ok](#title-here) [gone](missing.md) [bad](#no-such) [b](b.md#bs-page) "
        "[b2](b.md#b-page) [web](https://example.org/x#y)\n```\n[in code](nowhere.md)\n```\n"
    )
    assert broken_links(tmp_path / "a.md") == [
        "missing.md: no file missing.md",
        "#no-such: no heading with anchor #no-such in a.md",
        "b.md#b-page: no heading with anchor #b-page in b.md",
    ]


# -- every page tried where it shows a command ----------------------------------------------------
SHELL_BLOCK = re.compile(r"^```(?:bash|sh)\n(.*?)^```", re.M | re.S)
# what a command needs that a test cannot give it: a directory of earlier runs, a cluster, a
# placeholder to fill in, a page's plugin installed (buffer=oldest, agent=plain_ddpg or delayed_ddpg,
# relabel=near_future, env=pointmass-*: tests/replay/test_strategy_plugin.py, test_agent_plugin.py, test_goal_plugin.py
# and test_family_plugin.py install and train with them); the other tests run these
NEEDS_MORE = (
    "<",
    "...",
    "resume=",
    "hydra/launcher=slurm",
    "hydra/launcher=ray",
    "cluster=slurm",
    "SWEEP",
    "RUN_DIR",
    "oldest",
    "plain_ddpg",
    "delayed_ddpg",
    "near_future",
    "pointmass",
)


def documented_commands() -> list[tuple[str, str]]:
    """(page, command) for every `klperbench ...` line in a bash block of the README and docs/."""
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    found = []
    for page in pages:
        for block in SHELL_BLOCK.findall(page.read_text()):
            for line in block.replace("\\\n", " ").splitlines():
                for part in line.split("&&"):
                    command = part.split(" #")[0].strip()
                    if command == "klperbench" or command.startswith("klperbench "):
                        found.append((str(page.relative_to(ROOT)), command))
    return found


def _prepare(argv: list[str]) -> None:
    from klperbench.cli.main import prepare

    prepare(argv)


@pytest.mark.parametrize("page,command", documented_commands(), ids=lambda x: x if "/" in x or x.endswith(".md") else x[:90])
def test_every_documented_command_composes_and_passes_its_checks(page, command, tmp_path, monkeypatch):
    """The command's every job composed and checked as the command line does before it trains
    (cli.main.prepare): what a reader copies from the docs runs."""
    import shlex

    if any(marker in command for marker in NEEDS_MORE):
        pytest.skip(f"needs earlier runs, a cluster or a filled-in placeholder: {command}")
    monkeypatch.chdir(tmp_path)
    argv = shlex.split(command)[1:]
    if any(a in ("--help", "--version", "--hydra-help") or a.startswith(("--cfg", "--info")) for a in argv):
        pytest.skip("prints and exits; tests/cli/test_cli.py runs these")
    _prepare(argv)


BAD_EXAMPLE = re.compile(r"^\$ (klperbench .+?)(?:\s{2,}#.*)?\nklperbench: error: (.+)$", re.M)


def test_the_bad_input_page_shows_what_each_command_really_gets(tmp_path, monkeypatch):
    """docs/bad_input.md's `$ klperbench ...` lines, each followed by the error it prints: each is
    refused with that message (up to the page's "..." where it shortens one)."""
    import shlex

    from klperbench.errors import KlperbenchError

    examples = BAD_EXAMPLE.findall((ROOT / "docs" / "bad_input.md").read_text())
    assert len(examples) >= 7
    monkeypatch.chdir(tmp_path)
    for command, message in examples:
        with pytest.raises(KlperbenchError) as e:
            _prepare(shlex.split(command)[1:])
        shown = message.split(" ...")[0].rstrip(" .")
        assert str(e.value).startswith(shown), (command, str(e.value))


def test_the_docs_site_builds_strictly(tmp_path):
    """mkdocs.yml and docs/: `mkdocs build --strict` (warnings are errors: a page missing from the nav's
    files, a broken anchor)."""
    import subprocess
    import sys
    from pathlib import Path as P

    mkdocs = P(sys.executable).with_name("mkdocs")
    if not mkdocs.exists():
        pytest.fail("mkdocs is not installed: pip install -e '.[test]' (mkdocs-material is in the test extra)")
    import os

    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}  # material's notice of its end of life, not a page's problem
    r = subprocess.run([str(mkdocs), "build", "--strict", "-d", str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert (tmp_path / "site" / "index.html").exists() and (tmp_path / "site" / "strategies" / "index.html").exists()
    # every link of the built site resolves, the pages from outside docs/ (benchmarks/README.md) included
    assert dead_links(tmp_path / "site") == []
    assert (tmp_path / "site" / "benchmarks" / "index.html").exists()
    home = (tmp_path / "site" / "index.html").read_text()
    assert "pip install -e ." in home and "klperbench -m buffer=klper,per,uniform env=walker2d seed=0-4" in home  # a front door


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links, self.ids = [], set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if a.get("id"):
            self.ids.add(a["id"])
        self.links += [a[k] for k in ("href", "src") if a.get(k)]


def dead_links(site: Path) -> list[str]:
    """'page: link' for every relative href or src of the built site whose file, or anchor, is not there."""
    site = site.resolve()
    pages = {}
    for f in site.rglob("*.html"):
        parsed = _Links()
        parsed.feed(f.read_text(errors="replace"))
        pages[f.resolve()] = parsed
    dead = []
    for f, parsed in pages.items():
        for link in parsed.links:
            if re.match(r"^[a-z][a-z0-9+.-]*:", link) or link.startswith("//"):
                continue  # another site's
            path, _, anchor = link.partition("#")
            path = path.split("?")[0]
            target = ((site / path.lstrip("/")) if path.startswith("/") else (f.parent / path)).resolve() if path else f
            if path and (path.endswith("/") or target.is_dir()):
                target = target / "index.html"
            if not target.exists():
                dead.append(f"{f.relative_to(site)}: {link}")
            elif anchor and target in pages and anchor not in pages[target].ids:
                dead.append(f"{f.relative_to(site)}: {link} (no such anchor)")
    return dead


def test_the_built_site_checker_finds_a_dead_file_and_a_dead_anchor(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "index.html").write_text('<a href="a/">ok</a><a href="b/">dead</a><h2 id="top">t</h2><a href="#top">ok</a>')
    (tmp_path / "a" / "index.html").write_text('<a href="../#top">ok</a><a href="../index.html#nowhere">dead</a><img src="/x.png">')
    assert sorted(dead_links(tmp_path)) == [
        "a/index.html: ../index.html#nowhere (no such anchor)",
        "a/index.html: /x.png",
        "index.html: b/",
    ]
