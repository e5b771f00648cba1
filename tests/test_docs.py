"""The command lines of README.md and docs/*.md still work.

Convention (also in the README's "Tests" paragraph): every line of a fenced code block that starts
with ``python recipes/<recipe>.py`` (or ``make train ARGS="..."``) is a documented command. Each one
must parse: its overrides go through Hydra's override grammar and compose against the recipe's
config (so a renamed key, a missing ``+`` or a quoting mistake fails here). A command whose line
ends with the comment ``# doc-test: run`` is also run, as written, in a temporary folder and must
exit 0; only quick commands (a few seconds) get that mark. Placeholders in parse-only commands
are plain words (``PATH``, ``RUN``): Hydra's grammar refuses ``<run>`` unquoted.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser

from uav_torchrl.training import register_configs

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
RUN_MARK = "# doc-test: run"
HYDRA_RECIPES = {"dqn_train": "", "ddpg_ec3_train": "", "evaluate": "", "render_episode": "", "fig2a_coverage_vs_range": "recipe",
                 "fig2b_reward_vs_epoch": "recipe", "fig2c_trajectory": "recipe",
                 "fig3a_convergence_vs_sampling": "recipe", "fig3b_learning_rate": "recipe",
                 "fig3c_uav_speed": "recipe", "ablation_losses": "recipe"}
register_configs()


def documented_commands() -> list[tuple[str, str, bool]]:
    """(where, command, run?) for every command line in a fenced block of the docs."""
    out = []
    for doc in DOCS:
        lines, inside = doc.read_text().splitlines(), False
        i = 0
        while i < len(lines):
            line = lines[i]
            if line.strip().startswith("```"):
                inside = not inside
            elif inside and re.match(r"\s*(python recipes/|make train ARGS=)", line):
                start = i + 1
                while line.rstrip().endswith("\\") and i + 1 < len(lines):  # continuation lines
                    i += 1
                    line = line.rstrip()[:-1] + " " + lines[i].strip()
                run = line.rstrip().endswith(RUN_MARK)
                command = re.split(r"\s+#\s", line, maxsplit=1)[0].strip()  # drop the trailing comment
                out.append((f"{doc.name}:{start}", command, run))
            i += 1
    return out


COMMANDS = documented_commands()


def recipe_and_overrides(command: str) -> tuple[str, list[str]]:
    words = shlex.split(command)
    if words[0] == "make":  # make train ARGS="..." -> recipes/dqn_train.py
        return "dqn_train", shlex.split(words[2].split("=", 1)[1])
    return Path(words[1]).stem, [w for w in words[2:] if w != "-m"]


def test_the_docs_show_commands():
    assert len(COMMANDS) >= 20 and sum(run for *_, run in COMMANDS) >= 2


@pytest.mark.parametrize("where, command", [(w, c) for w, c, _ in COMMANDS], ids=[w for w, _, _ in COMMANDS])
def test_documented_command_parses(where, command):
    recipe, overrides = recipe_and_overrides(command)
    if recipe not in HYDRA_RECIPES:
        pytest.skip(f"{recipe} is not a Hydra recipe")
    parsed = OverridesParser.create().parse_overrides(overrides)  # the grammar: quoting, lists, dicts
    plain = [o.input_line for o in parsed
             if not o.is_sweep_override() and not o.key_or_group.startswith("hydra")]
    with initialize_config_dir(config_dir=str(ROOT / "configs" / HYDRA_RECIPES[recipe]), version_base="1.3"):
        compose(recipe, overrides=plain)  # the keys exist, the groups exist, the values fit


@pytest.mark.parametrize("where, command", [(w, c) for w, c, run in COMMANDS if run],
                         ids=[w for w, _, run in COMMANDS if run])
def test_documented_quick_command_runs(where, command, tmp_path):
    words = shlex.split(command)
    assert words[0] == "python", where
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    argv = [sys.executable, str(ROOT / words[1]), *words[2:], f"hydra.run.dir={tmp_path / 'run'}"]
    proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{where}: {command}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
