"""The repository keeps its promises: CI runs the README's test command, pins hold."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_test_command() -> str:
    readme = (ROOT / "README.md").read_text()
    commands = [line.strip() for line in readme.splitlines() if "pytest" in line and "--nbval" in line]
    assert len(commands) == 1, f"README.md should name one test command, found {commands}"
    return commands[0]


def test_ci_runs_exactly_the_readme_test_command():
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert _readme_test_command() in ci_lines


def test_the_installed_torch_is_the_pinned_one():
    # The pin and the environment the tests run in agree (a stale environment fails here).
    import torch

    pins = (ROOT / "environment.txt").read_text()
    pinned = re.search(r"^torch==(\S+)$", pins, flags=re.M)
    assert pinned, "environment.txt pins no torch version"
    assert torch.__version__.split("+")[0] == pinned.group(1)


def test_every_requirement_is_pinned():
    for line in (ROOT / "environment.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line and not line.startswith("-e"):
            assert "==" in line, f"environment.txt: {line!r} is not pinned"


def _report_sections() -> set[str]:
    """The numbers of REPORT.md's numbered headings ("## 2. Results" → "2", "### 4.3 The arms" → "4.3")."""
    headings = re.findall(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", (ROOT / "REPORT.md").read_text(), flags=re.M)
    return set(headings)


def test_every_pointer_into_the_report_names_a_section_it_has():
    # Code, notebooks and docs point into REPORT.md as "REPORT.md Section 4.4"; a section that moves must
    # take its pointers along.
    sections = _report_sections()
    assert {"1", "2.1", "3.5", "4.4", "5"} <= sections, sorted(sections)
    pointer = re.compile(r"REPORT(?:\.md)?,? \(?Sections? (\d+(?:\.\d+)?)")
    files = [*ROOT.glob("*.md"), *ROOT.glob("rgbdvs/**/*.py"), *ROOT.glob("scripts/*"), *ROOT.glob("tests/*.py"),
             *ROOT.glob("notebooks/*.ipynb"), *ROOT.glob("benchmarks/*.py")]
    dangling = [f"{path.relative_to(ROOT)}: Section {number}" for path in files if path.is_file()
                for number in pointer.findall(path.read_text()) if number not in sections]
    assert not dangling, dangling
