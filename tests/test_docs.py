"""The README and docs/: every relative link resolves inside the repository, the README fits a
page, and the profile examples of docs/profiles.md load with the package's own loader."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from urllib.parse import unquote

import pytest
import yaml

from sea_daemon.config import load_config
from sea_daemon.profiles import load_profile
from sea_daemon.service.api import INJECT_FRACTION_OF_DEFLECTION

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
README_MAX_LINES = 250

_FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.S | re.M)
_CODE_SPAN = re.compile(r"(`+)(?!`).*?(?<!`)\1(?!`)", re.S)
_INLINE = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]*)>?(?:\s+[\"'(][^)]*)?\)")
_REFDEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s.*)?$", re.M)
_HTML = re.compile(r"<(?:a|img)\b[^>]*?\b(?:href|src)\s*=\s*[\"']([^\"']*)[\"']", re.I)
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
_HEADING = re.compile(r"^#{1,6}[ \t]+(.+?)[ \t#]*$", re.M)


def markdown_files() -> list[Path]:
    """README.md and every page under docs/."""
    return [README, *sorted(DOCS.rglob("*.md"))]


def _without_code(text: str) -> str:
    """The text with fenced code blocks blanked (line numbers kept)."""
    return _FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)


def links(text: str) -> list[tuple[int, str]]:
    """(line number, target) of every Markdown or HTML link and image outside code blocks."""
    text = _without_code(text)
    out: list[tuple[int, str]] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        # a code span inside a link's text (`[`x`](y)`) is fine; one holding "[a](b)" is no link
        bare = _CODE_SPAN.sub(lambda m: "x" if "](" not in m.group(0) else "", line)
        for pattern in (_INLINE, _HTML):
            out.extend((lineno, m.group(1)) for m in pattern.finditer(bare))
        out.extend((lineno, m.group(1)) for m in _REFDEF.finditer(bare))
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text only
    text = text.replace("`", "").strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a Markdown file (repeated headings get -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    for m in _HEADING.finditer(_without_code(path.read_text(encoding="utf-8"))):
        base = slug(m.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def link_problem(source: Path, target: str) -> str | None:
    """Why `target`, linked from `source`, is not a link to a file of this repository; or None."""
    if not target:
        return "empty link"
    if _SCHEME.match(target) or target.startswith("//"):
        return "leaves the repository (an absolute URL)"
    if target.startswith("/"):
        return "an absolute path"
    path_part, _, anchor = target.partition("#")
    dest = (source.parent / unquote(path_part)).resolve() if path_part else source.resolve()
    try:
        dest.relative_to(ROOT)
    except ValueError:
        return "leaves the repository root"
    if not dest.exists():
        return f"{dest.relative_to(ROOT)} does not exist"
    if anchor and dest.suffix == ".md" and anchor.lower() not in anchors(dest):
        return f"no heading with anchor #{anchor} in {dest.relative_to(ROOT)}"
    return None


@pytest.mark.parametrize("path", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_resolves_inside_the_repository(path: Path) -> None:
    problems = [
        f"{path.relative_to(ROOT)}:{lineno}: ({target}) {why}"
        for lineno, target in links(path.read_text(encoding="utf-8"))
        if (why := link_problem(path, target)) is not None
    ]
    assert not problems, "\n".join(problems)


def test_the_link_checker_catches_bad_links() -> None:
    text = (
        "[ok](docs/api.md) [gone](docs/nope.md) [out](../outside/x.md) [web](https://example.org)\n"
        "```\n[in code](missing.md)\n```\n`[span](missing.md)` [anchor](README.md#no-such-heading)\n"
    )
    found = {target: link_problem(README, target) for _, target in links(text)}
    assert set(found) == {
        "docs/api.md",
        "docs/nope.md",
        "../outside/x.md",
        "https://example.org",
        "README.md#no-such-heading",
    }
    assert found["docs/api.md"] is None
    assert all(why for target, why in found.items() if target != "docs/api.md")


def test_the_readme_fits_a_page() -> None:
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines, at most {README_MAX_LINES}"


def test_the_readme_shows_the_ci_test_command() -> None:
    """.ci/run runs "the README's test command"; the README must show it verbatim."""
    assert "bash tools/test.sh -q" in (ROOT / ".ci" / "run").read_text()
    assert "bash tools/test.sh -q" in README.read_text(encoding="utf-8")


def test_the_readme_links_every_docs_page() -> None:
    linked = {(README.parent / t.partition("#")[0]).resolve() for _, t in links(README.read_text())}
    pages = {p.resolve() for p in DOCS.glob("*.md")}
    missing = sorted(str(p.relative_to(ROOT)) for p in pages - linked)
    assert not missing, f"README.md does not link {missing}"


def _repository_text_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            capture_output=True,
            check=True,
            timeout=30,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip("git is not available to list the repository's files")
    files = [ROOT / name for name in out.decode().split("\0") if name]
    return [f for f in files if f.is_file() and f.suffix not in {".png", ".json", ".pyc"}]


def test_nothing_names_a_directory_outside_the_repository() -> None:
    """Design notes outside the repository are no reader's to follow: nothing may point there."""
    outside = ".." + "/shared"  # not written in one piece, so this file does not match itself
    hits = []
    for path in _repository_text_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        hits += [
            f"{path.relative_to(ROOT)}:{n}" for n, line in enumerate(text.splitlines(), 1) if outside in line
        ]
    assert not hits, f"{outside} named in: {hits}"


def profile_examples() -> list[str]:
    """The YAML blocks of docs/profiles.md (every one is a complete profile)."""
    text = (DOCS / "profiles.md").read_text(encoding="utf-8")
    return re.findall(r"^```yaml[ \t]*\n(.*?)^```[ \t]*$", text, re.S | re.M)


def test_the_profiles_page_has_an_example_of_every_segment_type() -> None:
    from sea_daemon.profiles import SEGMENT_KEYS

    kinds = set()
    for block in profile_examples():
        data = yaml.safe_load(block)
        for seg in data["segments"] + [s for segs in data.get("inject", {}).values() for s in segs]:
            kinds.add(seg["type"])
    assert kinds == set(SEGMENT_KEYS), f"no example of {sorted(set(SEGMENT_KEYS) - kinds)}"


@pytest.mark.parametrize("index", range(len(profile_examples())))
def test_every_profile_example_loads(index: int, tmp_path: Path) -> None:
    """Each example, written to a file, loads as `sea run` and the daemon would take it."""
    block = profile_examples()[index]
    cfg = load_config()
    path = tmp_path / "example.yaml"
    path.write_text(block)
    profile = load_profile(
        path,
        max_torque=cfg.limits.torque_max,
        max_inject=INJECT_FRACTION_OF_DEFLECTION * cfg.limits.deflection_max,
    )
    assert profile.name == yaml.safe_load(block)["name"]
    samples = profile.compile(1000.0)
    assert len(samples) == pytest.approx(
        profile.duration * 1000, abs=len(profile.segments) * profile.repeat + 1
    )
    assert max(abs(x) for x in samples) <= cfg.limits.torque_max
