"""The documentation: the CLI reference is current, the site builds, every Python snippet runs,
the README keeps the set-up commands CI runs, and no tracked file points at notes a reader of
uavho does not have.

Snippets are the ```` ```python ```` blocks of README.md and docs/*.md. Each runs as written, in its
own interpreter, in a temporary folder, with ``UAVHO_CACHE_DIR`` set. A first line
``# docs-test: slow (reason)`` marks a snippet slow (it uses the full default scenario);
``# docs-test: skip (reason)`` skips it, with the reason shown by pytest.
"""

from __future__ import annotations

import enum
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
SNIPPET_TIMEOUT_S = 600

_FENCE = re.compile(r"^(?P<indent>[ \t]*)```python[^\n]*\n(?P<body>.*?)^(?P=indent)```[ \t]*$",
                    re.MULTILINE | re.DOTALL)
_MARKER = re.compile(r"^#\s*docs-test:\s*(?P<kind>\w+)\s*(?P<reason>.*)$")


def _doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def snippets() -> list[tuple[str, str]]:
    """(id, code) of every Python snippet, id = 'file:line'."""
    out = []
    for path in _doc_files():
        text = path.read_text(encoding="utf-8")
        for m in _FENCE.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            indent = m.group("indent")
            body = "".join(ln.removeprefix(indent)
                           for ln in m.group("body").splitlines(keepends=True))
            out.append((f"{path.relative_to(ROOT)}:{line}", body))
    return out


#: a snippet followed by "prints" and a ```text block: what it must print, exactly
_PRINTS = re.compile(r"\s*prints\s*\n\s*```text\n(?P<out>.*?)^```", re.MULTILINE | re.DOTALL)


def printed() -> dict[str, str]:
    """id -> the output the documentation says a snippet prints (only where it says so)."""
    out = {}
    for path in _doc_files():
        text = path.read_text(encoding="utf-8")
        for m in _FENCE.finditer(text):
            after = _PRINTS.match(text, m.end())
            if after:
                line = text.count("\n", 0, m.start()) + 1
                out[f"{path.relative_to(ROOT)}:{line}"] = after.group("out")
    return out


def _params():
    params = []
    shown = printed()
    for sid, code in snippets():
        first = code.lstrip("\n").splitlines()[0] if code.strip() else ""
        marks = []
        m = _MARKER.match(first.strip())
        if m and m.group("kind") == "slow":
            marks.append(pytest.mark.slow)
        params.append(pytest.param(code, shown.get(sid), id=sid, marks=marks))
    return params


# --------------------------------------------------------------------------- (a) CLI reference


def test_cli_reference_is_current():
    """docs/cli.md is what docs/gen_cli.py renders from the Typer app today."""
    r = subprocess.run([sys.executable, str(DOCS / "gen_cli.py"), "--check"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr.strip() or r.stdout.strip()


def test_cli_generator_lists_every_option_and_is_width_independent():
    """Every option of every command is on the page, with its default; the terminal width does not
    change a byte."""
    sys.path.insert(0, str(DOCS))
    try:
        import gen_cli
    finally:
        sys.path.remove(str(DOCS))
    group = gen_cli.click_command()
    # rendered once first: the command modules' consoles take their width when first imported,
    # and one imported under COLUMNS=40 would print narrow tables in every test after this one
    plain = gen_cli.render(group)
    old = os.environ.get("COLUMNS")
    try:
        os.environ["COLUMNS"] = "40"
        narrow = gen_cli.render(group)
        os.environ["COLUMNS"] = "300"
        wide = gen_cli.render(group)
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    assert narrow == wide == plain
    ctx = group.context_class(group, info_name="uavho")
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        assert f"## uavho {name} {{#{name}}}" in narrow
        section = narrow.split(f"## uavho {name} ", 1)[1].split("\n## uavho ", 1)[0]
        for p in command.params:
            for opt in p.opts if p.param_type_name == "option" else [p.metavar or p.name]:
                assert f"`{opt}`" in section, f"{opt} of uavho {name} is missing"
    assert "| `--threshold` | float | -65.0 |" in narrow  # plan's type and default


class _ToyFormat(enum.StrEnum):  # at module level: Typer resolves the string annotations here
    png = "png"
    pdf = "pdf"


def test_cli_generator_renders_choices_flags_and_arguments():
    """The generator also handles what the current CLI does not use yet: Enum choices, on/off
    flags, repeatable options, arguments (a toy Typer app)."""
    import typer

    sys.path.insert(0, str(DOCS))
    try:
        import gen_cli
    finally:
        sys.path.remove(str(DOCS))

    toy = typer.Typer(add_completion=False)

    @toy.command("draw")
    def draw(folder: Path = typer.Argument(..., help="A folder."),
             fmt: _ToyFormat = typer.Option(_ToyFormat.png, "--format",
                                            help="File format | kind <x>."),
             force: bool = typer.Option(False, "--force", help="Redo it."),
             tag: list[str] = typer.Option(None, "--tag", help="A tag (repeat).")) -> None:
        """Draw things.

        Second paragraph."""

    @toy.command("other")
    def other() -> None:
        """Another command."""

    page = gen_cli.render(typer.main.get_command(toy))
    assert "## uavho draw {#draw}" in page and "[`uavho other`](#other)" in page
    assert "| `--format` | choice: `png`, `pdf` | png | File format \\| kind &lt;x&gt;. |" in page
    assert "| `--force` | flag | off | Redo it. |" in page
    assert "repeatable" in page.split("`--tag`", 1)[1].split("\n", 1)[0]
    assert "| required | A folder. |" in page
    assert "Draw things.\n\nSecond paragraph." in page


# --------------------------------------------------------------------------- (b) the site


def test_mkdocs_build_strict(tmp_path):
    """The site builds with every warning an error (broken links and anchors included)."""
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
                        "-f", str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
                       env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert r.returncode == 0, (r.stderr or r.stdout)[-3000:]
    assert (tmp_path / "site" / "cli" / "index.html").is_file()
    assert (tmp_path / "site" / "img" / "trajectories-80m.png").is_file()


# --------------------------------------------------------------------------- (c) snippets


def test_there_are_snippets_and_markers_are_known():
    found = snippets()
    assert len(found) >= 10, [sid for sid, _ in found]
    assert any(sid.startswith("README.md:") for sid, _ in found)
    for sid, code in found:
        first = code.lstrip("\n").splitlines()[0].strip() if code.strip() else ""
        if "docs-test" in first:
            m = _MARKER.match(first)
            assert m and m.group("kind") in ("slow", "skip"), f"{sid}: unknown marker {first!r}"
            assert m.group("reason").strip("() "), f"{sid}: a marker needs a visible reason"


@pytest.fixture(scope="session")
def snippet_cache(tmp_path_factory) -> str:
    """The heatmap cache the snippets use: $UAVHO_CACHE_DIR if set (CI sets it), else a fresh
    one."""
    return os.environ.get("UAVHO_CACHE_DIR") or str(tmp_path_factory.mktemp("heatmaps"))


def test_the_readme_example_says_what_it_prints():
    assert any(sid.startswith("README.md:") for sid in printed())


@pytest.mark.parametrize("code, expected", _params())
def test_snippet_runs(code, expected, tmp_path, snippet_cache):
    first = code.lstrip("\n").splitlines()[0].strip() if code.strip() else ""
    m = _MARKER.match(first)
    if m and m.group("kind") == "skip":
        pytest.skip(m.group("reason").strip("() ") or "no reason given")
    script = tmp_path / "snippet.py"
    script.write_text(code, encoding="utf-8")
    env = {**os.environ, "UAVHO_CACHE_DIR": snippet_cache, "MPLBACKEND": "Agg",
           "PYTHONDONTWRITEBYTECODE": "1"}
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=SNIPPET_TIMEOUT_S, check=False)
    assert r.returncode == 0, f"the snippet failed:\n{code}\n--- stderr ---\n{r.stderr[-3000:]}"
    if expected is not None:  # the documentation shows its output: it must be the output
        assert r.stdout == expected


# --------------------------------------------------------------------------- set-up commands


MAIN_JOB = "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && uavho sweep"
TEST_JOB = ('python3 -m venv .venv && . .venv/bin/activate && pip install -q -e ".[test]" && '
            "python -m pytest -q")


def test_readme_keeps_the_two_setup_commands_in_sync_with_ci():
    readme = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert MAIN_JOB in readme
    assert TEST_JOB in readme
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert 'pip install -q -e ".[test]" && python -m pytest -q' in ci


def test_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines; move reference material to docs/"
    image = DOCS / "img" / "trajectories-80m.png"
    assert image.is_file() and image.stat().st_size < 300_000


# --------------------------------------------------------------------------- (d) references


#: Forms that point at design notes outside the repository (spelled in pieces so that this file
#: does not match itself).
FORBIDDEN = ("SPEC" + " §", "SPEC" + ".md", "models" + ".md", "STYLE" + ".md", "shared" + "/")


def test_no_tracked_file_cites_notes_outside_the_repository():
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    files = subprocess.run([git, "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True,
                           timeout=60).stdout.decode().split("\0")
    hits = []
    for name in filter(None, files):
        path = ROOT / name
        if not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:  # binary
            continue
        text = data.decode("utf-8", errors="replace")
        for n, line in enumerate(text.splitlines(), 1):
            for form in FORBIDDEN:
                if form in line:
                    hits.append(f"{name}:{n}: {form}")
    assert not hits, f"{len(hits)} references, e.g.\n" + "\n".join(hits[:20])


def test_examples_use_placeholder_hosts_not_routable_addresses():
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    files = subprocess.run([git, "ls-files"], cwd=ROOT, capture_output=True, check=True, text=True,
                           timeout=60).stdout.split()
    address = re.compile(r"(?:tcp|tls|ws|http|https)://(?!127\.)\d{1,3}(?:\.\d{1,3}){3}")
    hits = [f"{name}: {m.group(0)}" for name in files if name.endswith((".py", ".md", ".toml"))
            for m in address.finditer((ROOT / name).read_text(encoding="utf-8", errors="replace"))]
    assert not hits, hits


def test_the_formats_page_names_every_column_of_the_run_table():
    """docs/formats.md names every column of runs.csv (spec.COLUMNS declares them)."""
    from uavho.sweep import RUN_COLUMNS
    line = next(ln for ln in (DOCS / "formats.md").read_text(encoding="utf-8").splitlines()
                if ln.startswith("| `runs.csv` |"))
    named = [c for c in re.findall(r"[a-z_]+", " ".join(re.findall(r"`([^`]+)`", line)))
             if c in RUN_COLUMNS]
    assert sorted(set(RUN_COLUMNS) - set(named)) == []


def test_the_readme_counts_the_tests_it_names():
    """Where the README's reliability table (or docs/reliability.md) gives a test file's number
    of tests, it is the number pytest collects there."""
    claimed = {}
    for page in ("README.md", "docs/reliability.md"):
        text = (ROOT / page).read_text(encoding="utf-8")
        for f, n in re.findall(r"`tests/(test_\w+\.py)` \((\d+)", text):
            assert claimed.setdefault(f, int(n)) == int(n), (page, f)  # the pages agree
    assert claimed
    r = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                        *[f"tests/{f}" for f in claimed]], cwd=ROOT, capture_output=True,
                       text=True, timeout=300, check=False)
    found = {f: sum(ln.startswith(f"tests/{f}::") for ln in r.stdout.splitlines())
             for f in claimed}
    assert found == claimed
