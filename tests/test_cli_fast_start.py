"""Fast start: building the command line's parser, and ``--help`` of every subcommand, imports none
of the heavy libraries (numpy, scipy, moderngl, matplotlib, PIL, glfw) nor our library modules;
the help's defaults mirrored in the ``cmd_*`` modules agree with the library's own constants."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("numpy", "scipy", "moderngl", "matplotlib", "PIL", "glfw")

# In a fresh interpreter: the parser, then `--help` of each subcommand (and of each action of a
# group), SystemExit caught; print the heavy modules and our library modules that were imported.
PROBE = """
import contextlib, io, json, sys
from vrfighter.runtime import cli
parser = cli.build_parser()
names = cli.subcommands(parser)
helped = []
for argv in [["--help"]] + [[n, "--help"] for n in names] + [[g, a, "--help"] for g, a in GROUP_ACTIONS]:
    with contextlib.redirect_stdout(io.StringIO()) as out:
        try:
            cli.build_parser().parse_args(argv)
        except SystemExit as exit:
            helped.append((argv, exit.code, len(out.getvalue())))
ours = sorted(m for m in sys.modules if m.startswith("vrfighter.")
              and not m.startswith(("vrfighter.runtime.cli", "vrfighter.runtime.render.modes",
                                    "vrfighter.runtime.cluster.command"))
              and m not in ("vrfighter.runtime", "vrfighter.runtime.render", "vrfighter.runtime.cluster"))
print(json.dumps({"names": names, "helped": helped, "heavy": [m for m in HEAVY if m in sys.modules],
                  "ours": ours}))
"""

GROUP_ACTIONS = [("db", "build"), ("db", "query"), ("db", "report"), ("motion", "strike"), ("motion", "info"),
                 ("tracker", "listen"), ("rig", "check"), ("calibrate", "room"), ("calibrate", "screens"),
                 ("data", "fetch")]


def _probe() -> dict:
    code = f"HEAVY = {HEAVY!r}\nGROUP_ACTIONS = {GROUP_ACTIONS!r}\n" + PROBE
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_help_of_every_subcommand_imports_no_heavy_module():
    result = _probe()
    assert {"run", "db", "motion", "rig", "calibrate", "sim-tracker", "render-still", "bench"} <= set(result["names"])
    # every --help printed something and exited 0
    assert len(result["helped"]) == 1 + len(result["names"]) + len(GROUP_ACTIONS)
    assert all(code == 0 and size > 0 for _, code, size in result["helped"]), result["helped"]
    assert result["heavy"] == []
    # nor our library: only the CLI, the presenters' names and the node's arguments (stdlib only) are loaded
    assert result["ours"] == []


def test_cli_modules_import_only_the_standard_library_at_their_top():
    """No ``cmd_*`` module imports another ``cmd_*`` module; only the table (``cli/__init__``) does."""
    import ast
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "runtime" / "cli"
    for path in sorted(folder.glob("cmd_*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, ast.ImportFrom):
                assert node.level == 0 and not (node.module or "").startswith("vrfighter") \
                    or node.module == "__future__", f"{path.name}: top-level import of {node.module}"
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                assert "cmd_" not in (node.module or "") and not any("cmd_" in a.name for a in node.names), \
                    f"{path.name} imports a cmd_* module"


def test_defaults_shown_in_the_help_agree_with_the_library():
    from vrfighter.drivers.receiver import DEFAULT_PORT
    from vrfighter.runtime.cli import cmd_sim, cmd_tracker
    from vrfighter.sim.command_server import DEFAULT_COMMAND_PORT
    from vrfighter.sim.sender import DEFAULT_DATA_PORT
    from vrfighter.sim.tracker import MAX_RATE_HZ

    assert cmd_tracker.DEFAULT_PORT == DEFAULT_PORT
    assert (cmd_sim.DEFAULT_DATA_PORT, cmd_sim.DEFAULT_COMMAND_PORT, cmd_sim.MAX_RATE_HZ) == \
        (DEFAULT_DATA_PORT, DEFAULT_COMMAND_PORT, MAX_RATE_HZ)


def test_no_module_outside_the_cli_imports_a_cmd_module():
    import ast
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    for folder in ("motion", "rig", "drivers", "sim", "calibration", "bench", "runtime/app", "runtime/data",
                   "runtime/render", "vrfighter"):
        for path in sorted((repo / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    names = [getattr(node, "module", None) or ""] + [a.name for a in node.names]
                    assert not any("cmd_" in n for n in names), f"{path.relative_to(repo)} imports {names}"
