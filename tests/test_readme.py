"""The README's two commands are the ones CI runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_commands():
    readme = ROOT / "README.md"
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    setup = ci[ci.index("# README set-up command:") + 1]
    tests = ci[ci.index("# README test command:") + 1]
    text = readme.read_text()
    assert setup in text, "README must show the set-up command CI runs"
    assert tests in text, "README must show the test command CI runs"
