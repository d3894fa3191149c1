"""The documentation site builds with ``mkdocs build --strict``: every page in the nav, every
link and anchor resolving, the firmware's READMEs included, the API pages rendered from the
docstrings without a warning (mkdocs, mkdocs-material, mkdocstrings and the include plugin are
in the dev extra)."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_mkdocs_build_strict(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
         str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    site = tmp_path / "site"
    errata = (site / "errata" / "index.html").read_text()
    for label in [f"e{k}" for k in range(1, 13)] + ["dynamics", "forward-geometry",
                                                     "ill-posed-cost", "notation"]:
        assert f'id="{label}"' in errata, label
    # the firmware's own documents are included, not copied
    assert "Pin map" in (site / "firmware-reference" / "index.html").read_text()
    assert "SYNC0" in (site / "protocol" / "index.html").read_text()
    # mkdocstrings rendered the API from the docstrings
    kin = (site / "api" / "kinematics" / "index.html").read_text()
    assert 'id="falcon_twin.kinematics.inverse"' in kin
    # and the docstrings' errata citations link to their entries (scripts/mkdocs_hooks.py)
    assert '<a href="../../errata/#e8">ERRATA E8</a>' in kin


def test_every_errata_entry_the_code_cites_is_on_the_errata_page():
    """"ERRATA E5", "ERRATA E1-E3", "ERRATA E9 and E12", "ERRATA, dynamics" in the package,
    the tests, the firmware and the README resolve to a heading of docs/errata.md."""
    page = (ROOT / "docs" / "errata.md").read_text()
    anchors = set(re.findall(r"\{#([\w-]+)\}", page))
    cited = set()
    files = [*(ROOT / "falcon_twin").rglob("*.py"), *(ROOT / "tests").glob("*.py"),
             ROOT / "README.md", *(ROOT / "docs").rglob("*.md")]
    for path in files:
        text = path.read_text()
        for m in re.finditer(r"ERRATA,?\s+(E\d+(?:\s*(?:-|and|,)\s*E\d+)*)", text):
            nums = [int(n) for n in re.findall(r"E(\d+)", m.group(1))]
            if "-" in m.group(1):
                nums = list(range(nums[0], nums[-1] + 1))
            cited |= {f"e{n}" for n in nums}
        for m in re.finditer(r"ERRATA,?\s+(dynamics|forward\s+geometry|notation)", text, re.I):
            cited.add("-".join(m.group(1).lower().split()))
    assert {"e3", "e5", "e12", "dynamics"} <= cited  # the scan finds the code's citations
    assert cited <= anchors, sorted(cited - anchors)


def test_every_test_the_docs_cite_exists():
    """The errata page and the others say which test checks a claim
    (``tests/test_kinematics.py::test_...``): a renamed or removed test fails here."""
    cited = 0
    for page in sorted((ROOT / "docs").rglob("*.md")):
        for path, name in re.findall(r"(tests/[\w/]+\.py)::(\w+)", page.read_text()):
            cited += 1
            source = ROOT / path
            assert source.is_file(), f"{page.name}: no file {path}"
            assert re.search(rf"^def {name}\(", source.read_text(), re.M), \
                f"{page.name}: {path} has no test {name}"
    assert cited >= 20, cited


def test_docs_do_not_cite_files_outside_the_repository():
    """The errata and the design notes are the project's own pages; nothing points at the
    session's shared ERRATA.md or NOTES.md."""
    for path in [ROOT / "mkdocs.yml", *sorted((ROOT / "docs").rglob("*.md"))]:
        text = path.read_text()
        for bad in ("ERRATA.md", "NOTES.md", "(NOTES)", "shared/"):
            assert bad not in text, f"{path.relative_to(ROOT)} cites {bad!r}"


def test_errata_citations_become_links_outside_code_and_links():
    spec = importlib.util.spec_from_file_location("mkdocs_hooks",
                                                  ROOT / "scripts" / "mkdocs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    html = ("<p>eq 21 (ERRATA E5), eq 42 (ERRATA, dynamics) and ERRATA,\n    forward geometry; "
            "the errata; see ERRATA.</p><code>ERRATA E3</code><a href='x'>ERRATA E4</a>")
    out = hooks.link_citations(html, "../errata/")
    assert '<a href="../errata/#e5">ERRATA E5</a>' in out
    assert '<a href="../errata/#dynamics">ERRATA, dynamics</a>' in out
    assert 'href="../errata/#forward-geometry"' in out
    assert '<a href="../errata/">ERRATA</a>.' in out and "the errata;" in out
    assert "<code>ERRATA E3</code>" in out and "<a href='x'>ERRATA E4</a>" in out


def _sh_lines():
    """Command lines of the ```sh blocks of the docs and the firmware documents they include."""
    pages = [*sorted((ROOT / "docs").rglob("*.md")), ROOT / "firmware" / "README.md",
             ROOT / "firmware" / "PROTOCOL.md"]
    for page in pages:
        for block in re.findall(r"```sh\n(.*?)```", page.read_text(), re.S):
            for line in block.splitlines():
                line = line.split(" #")[0].strip()
                if line:
                    yield page.relative_to(ROOT), line


def test_every_command_the_docs_show_parses_and_every_script_exists():
    """A renamed option or a moved script makes the docs fail here, not the reader. Lines with
    placeholders ([--out DIR], ...) are skipped."""
    import contextlib
    import io
    import shlex

    from falcon_twin.cli import build_parser

    parser = build_parser()
    bad, parsed = [], 0
    for page, line in _sh_lines():
        for path in re.findall(r"\b((?:experiments|scripts|tests)/[\w/.-]+\.(?:py|sh))", line):
            if not (ROOT / path).is_file():
                bad.append(f"{page}: {line}: no file {path}")
        m = re.match(r"^(?:\.venv/bin/)?falcon-twin\s+(.*)$", line)
        if not m or "[" in line or "..." in line:
            continue
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                parser.parse_args(shlex.split(m.group(1)))
            parsed += 1
        except SystemExit:
            bad.append(f"{page}: {line}: {err.getvalue().strip().splitlines()[-1:]}")
    assert parsed >= 30, parsed  # the scan finds the docs' commands
    assert not bad, "\n".join(bad)
