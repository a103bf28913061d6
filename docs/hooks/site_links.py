"""mkdocs hook: the pages that live outside docs/ but are linked from it, put on the site, and every
relative link rewritten to where its target is on the site.

The markdown in docs/ is written for reading in the repository (GitHub shows `../benchmarks/README.md`);
on the built site such a link would be dead. Here each file of EXTRA becomes a page of the site, and a
link from any page (these included) is resolved against the page's place in the repository, then
pointed at that file's place on the site. tests/project/test_docs.py checks every link of the built HTML.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
# repository path -> its page on the site (a docs/ file excluded under its own name is shown under another:
# study_td3/index.md and README.md would both be study_td3/index.html)
EXTRA = {
    "benchmarks/README.md": "benchmarks.md",
    "docs/study_td3/index.md": "study_td3/halfcheetah.md",
}
LINK = re.compile(r"(\]\()([^)\s#]+)(#[^)\s]*)?(\))")


def _repo_path(src_uri: str) -> str:
    """Where a site page's markdown lives in the repository."""
    for repo, site in EXTRA.items():
        if site == src_uri:
            return repo
    return f"docs/{src_uri}"


def _site_path(repo: str) -> str | None:
    if repo in EXTRA:
        return EXTRA[repo]
    return repo.removeprefix("docs/") if repo.startswith("docs/") else None


def on_files(files, config):
    for repo, site in EXTRA.items():
        files.append(File.generated(config, site, abs_src_path=str(ROOT / repo)))
    return files


def on_page_markdown(markdown: str, page, config, files):
    here = posixpath.dirname(_repo_path(page.file.src_uri))
    page_dir = posixpath.dirname(page.file.src_uri)

    def rewrite(m: re.Match) -> str:
        target = m.group(2)
        if "://" in target or target.startswith(("mailto:", "/")):
            return m.group(0)
        repo = posixpath.normpath(posixpath.join(here, target))
        site = _site_path(repo)
        if site is None:
            return m.group(0)  # not on the site: the built-HTML test names it
        return f"{m.group(1)}{posixpath.relpath(site, page_dir or '.')}{m.group(3) or ''}{m.group(4)}"

    return LINK.sub(rewrite, markdown)
