"""The README's two commands are the ones CI and users run."""

from __future__ import annotations

import re

from conftest import REPO


def readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("## The two commands", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```sh\n(.*?)\n```", section, re.S)


def test_readme_has_exactly_two_commands_run_and_test():
    commands = readme_commands()
    assert len(commands) == 2
    assert commands[0].endswith("vrfighter run --sim")
    assert "pytest" in commands[1]


def test_ci_runs_the_readme_test_command_verbatim():
    ci = (REPO / ".ci/run").read_text(encoding="utf-8")
    match = re.search(r'^test_command="(.*)"$', ci, re.M)
    assert match and match.group(1) == readme_commands()[1]
