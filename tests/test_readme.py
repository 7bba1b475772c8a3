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


def _shell_lines(text: str) -> list[str]:
    """The lines of the ```bash blocks, continuation lines joined, comments dropped."""
    import re

    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            out.append(line.split(" #", 1)[0].strip())
    return out


def test_the_documented_exo_gym_commands_parse_as_written():
    import shlex

    from baselines.cli import build_parser

    parser = build_parser()
    commands = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for line in _shell_lines(doc.read_text()):
            for part in line.split("&&"):
                words = shlex.split(part)
                if words[:1] == ["exo-gym"] and not any("$" in w for w in words):
                    commands.append((doc.name, words))
    assert len(commands) > 10
    for name, words in commands:
        try:
            parser.parse_args(words[1:])
        except SystemExit:
            raise AssertionError(f"{name}: {' '.join(words)} does not parse") from None


def test_the_generated_tables_are_current():
    """Every ``<!-- table: NAME -->`` block of the README and the docs equals what its JSON source renders."""
    from baselines.tables import ROOT as TABLES_ROOT
    from baselines.tables import update

    assert TABLES_ROOT == ROOT
    stale = {p.name: update(p, check=True) for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]}
    assert not any(stale.values()), f"run python -m baselines.tables: {stale}"
    assert "<!-- table: v1-scripted -->" in (ROOT / "README.md").read_text()
