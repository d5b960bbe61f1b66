"""The user documentation stands on its own: no pointers outside the repository, no dead links."""

import re
from pathlib import Path
from urllib.parse import unquote

import pytest

from helpers import docs_hooks

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"

# Pointers to the developers' shared folder, which users of the repository do not have.
FORBIDDEN = ("MODEL.md", "../shared")

# Markdown links and images, [text](target) and ![alt](target), with an optional title;
# reference definitions, [label]: target; and HTML src= / href= attributes.
INLINE_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_LINK = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.M)
HTML_LINK = re.compile(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", re.I)


def user_documents() -> list[Path]:
    return [README, *sorted(p for p in DOCS.rglob("*") if p.is_file())]


def _without_code(text: str) -> str:
    """The text with fenced code blocks and inline code removed (links there are not links)."""
    text = re.sub(r"^(```|~~~).*?^\1", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def relative_links(text: str) -> list[str]:
    prose = _without_code(text)
    targets = INLINE_LINK.findall(prose) + REFERENCE_LINK.findall(prose) + HTML_LINK.findall(prose)
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:|^#|^//", t, re.I)]


def test_docs_folder_exists():
    assert (DOCS / "conventions.md").is_file()


@pytest.mark.parametrize("path", user_documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_pointer_outside_the_repository(path):
    text = path.read_text(encoding="utf-8", errors="replace")
    for needle in FORBIDDEN:
        lines = [n for n, line in enumerate(text.splitlines(), 1) if needle in line]
        assert not lines, f"{path.relative_to(ROOT)} mentions {needle!r} on line(s) {lines}"


def test_readme_has_links_to_check():
    links = relative_links(README.read_text(encoding="utf-8"))
    assert "docs/conventions.md" in links
    assert any(link.endswith(".png") for link in links)


def _missing_targets(path: Path) -> list[str]:
    missing = []
    for target in relative_links(path.read_text(encoding="utf-8")):
        file_part = unquote(target.split("#", 1)[0].split("?", 1)[0])
        resolved = (path.parent / file_part).resolve()
        if not resolved.is_relative_to(ROOT) or not resolved.exists():
            missing.append(target)
    return missing


def test_readme_relative_links_point_to_files():
    missing = _missing_targets(README)
    assert not missing, f"README.md links to files that are not in the repository: {missing}"


MARKDOWN_PAGES = [p for p in user_documents() if p.suffix == ".md"] + [ROOT / "CHANGELOG.md", ROOT / "ARCHITECTURE.md"]


@pytest.mark.parametrize("path", MARKDOWN_PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_of_every_page_point_to_files(path):
    """As GitHub resolves them, from the page's folder (the site build checks its own links)."""
    missing = _missing_targets(path)
    assert not missing, f"{path.relative_to(ROOT)} links to files that are not in the repository: {missing}"


def test_readme_reaches_the_key_pages_in_one_click():
    links = {unquote(t.split("#", 1)[0]) for t in relative_links(README.read_text(encoding="utf-8"))}
    assert {"docs/how-to/embed-c.md", "docs/reference/parameters.md", "docs/how-to/fmu.md"} <= links


def test_link_checker_finds_a_dead_link():
    # Inside the repository (build/ is ignored by git), so that ../../ leaves it.
    page = ROOT / "build" / "docs-link-sample.md"
    page.parent.mkdir(exist_ok=True)
    page.write_text("[ok](docs-link-sample.md) [dead](nothing-here.md) ![img](../../outside.png)")
    try:
        assert _missing_targets(page) == ["nothing-here.md", "../../outside.png"]
    finally:
        page.unlink()


def test_link_finder_sees_markdown_links_and_images():
    text = (
        'See [a](docs/a.md) and ![b](img/b.png "t"), not [c](https://x.org), [d](#top),\n'
        '`[e](code.md)` or\n```\n[f](fenced.md)\n```\n[g]: ref/g.md\n<img src="h.png">\n'
    )
    assert relative_links(text) == ["docs/a.md", "img/b.png", "ref/g.md", "h.png"]


def test_operation_counts_quoted_in_the_pages_are_those_of_the_generated_c():
    """A page that quotes a function's operation count in its own words (embed-c.md: the Jacobian's)
    quotes generated/'s C, so that the count moves with the emitter."""
    files = sorted((ROOT / "generated").glob("*.[ch]"))
    generated = " ".join(" ".join(f.read_text() for f in files).replace("*", " ").split())
    quoted = []
    for path in user_documents():
        if path.suffix != ".md":
            continue
        # the generated blocks (c-api.md's declarations) are the hooks' own, which --check keeps current
        text = " ".join(docs_hooks().without_generated_blocks(path.read_text()).replace("*", " ").split())
        for count in re.findall(r"Operations per call: ([^;.(]+?)[;.(]", text):
            quoted.append(count)
            assert f"Operations per call: {count}" in generated, f"{path.name}: {count}"
    assert quoted
