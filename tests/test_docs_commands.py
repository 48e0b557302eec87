"""Every ``pebs-*`` command line in the README and docs/*.md composes.

The command lines are read from the fenced code blocks of ``README.md`` and ``docs/*.md``
(``docs/notes/`` is history: its commands ran at their commits). A line may start with
``.venv/bin/``, chain commands with ``&&`` or ``;``, go on after a trailing backslash and end
in a ``#`` comment. Each ``pebs-*`` command that is a Hydra app (found from
``[project.scripts]`` and its module's ``@hydra.main(config_name=...)``) is composed in-process
with its overrides, as ``--cfg job`` would, but without a subprocess per line; a sweep
(``-m``, ``a,b``, ``range(...)``) composes with each swept key at its first value. Commands that
are not Hydra apps (``pebs-export RUN``, ``pebs-report DIR``: argparse) are skipped; a
``pebs-*`` name that is no console script fails.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

try:
    import tomllib
except ImportError:  # Python 3.10
    tomllib = None

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^\s*(```|~~~)")
MULTIRUN_FLAGS = {"-m", "--multirun"}


def console_scripts() -> dict[str, str]:
    """``pebs-*`` name -> ``module:function`` from pyproject's ``[project.scripts]``."""
    text = (ROOT / "pyproject.toml").read_text()
    if tomllib is not None:
        return dict(tomllib.loads(text)["project"]["scripts"])
    table = text.split("[project.scripts]", 1)[1].split("\n[", 1)[0]  # Python 3.10: no tomllib
    return dict(re.findall(r'^\s*([\w-]+)\s*=\s*"([^"]+)"', table, flags=re.MULTILINE))


def hydra_config_name(entry: str) -> str | None:
    """The ``config_name`` of the ``@hydra.main`` decorating ``entry``'s function, or None
    when it is no Hydra app (read from the module's source, so nothing is imported)."""
    module, function = entry.split(":")
    source = (ROOT / Path(*module.split("."))).with_suffix(".py").read_text()
    match = re.search(r"@hydra\.main\(([^)]*)\)\s*\n(?:\s*@[^\n]*\n)*\s*def " + re.escape(function) + r"\(", source)
    if not match:
        return None
    name = re.search(r"config_name\s*=\s*[\"']([^\"']+)[\"']", match.group(1))
    return name.group(1) if name else None


def code_lines(path: Path):
    """``(line number, logical line)`` of the fenced code blocks, continuations joined."""
    inside, pending, start = False, "", 0
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if FENCE.match(line):
            inside, pending = not inside, ""
            continue
        if not inside:
            continue
        if not pending:
            start = number
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        yield start, pending + line
        pending = ""


def documented_commands():
    """``(where, script name, arguments)`` of every ``pebs-*`` command in the docs, in order."""
    found = []
    for path in DOCS:
        for number, line in code_lines(path):
            try:
                words = shlex.split(line, comments=True)
            except ValueError as error:  # an unbalanced quote: report it as the line's failure
                found.append((f"{path.relative_to(ROOT)}:{number}", "<shell>", [str(error), line]))
                continue
            command: list[str] = []
            for word in [*words, "&&"]:
                if word in ("&&", ";", "||"):
                    if command:
                        name = command[0].removeprefix(".venv/bin/")
                        if name.startswith("pebs-"):
                            found.append((f"{path.relative_to(ROOT)}:{number}", name, command[1:]))
                    command = []
                else:
                    command.append(word)
    return found


def first_of_each_sweep(arguments: list[str]) -> list[str]:
    """The overrides with every sweep (``a,b``, ``range(3)``, ``glob(...)``) at its first value."""
    parser = OverridesParser.create()
    overrides = []
    for override in parser.parse_overrides([a for a in arguments if a not in MULTIRUN_FLAGS]):
        if override.is_sweep_override():
            first = next(iter(override.sweep_string_iterator()))
            overrides.append(f"{override.get_key_element()}={first}")
        else:
            overrides.append(override.input_line)
    return overrides


def distinct(commands):
    """One ``(places, name, arguments)`` per distinct command (a command written on several
    pages is composed once: each compose costs ~0.2 s)."""
    places: dict[tuple, list[str]] = {}
    for where, name, arguments in commands:
        places.setdefault((name, tuple(arguments)), []).append(where)
    return [(", ".join(wheres), name, list(arguments)) for (name, arguments), wheres in places.items()]


SCRIPTS = console_scripts()
CONFIGS = {name: hydra_config_name(entry) for name, entry in SCRIPTS.items()}
COMMANDS = documented_commands()
DISTINCT = distinct(COMMANDS)


def test_the_docs_hold_commands_and_the_apps_are_known():
    assert len(COMMANDS) >= 40, COMMANDS  # the extractor still finds the README's and the pages' commands
    for app in ("pebs-train", "pebs-eval", "pebs-tables", "pebs-bench", "pebs-exploit", "pebs-maps", "pebs-demo"):
        assert CONFIGS[app], f"{app}: no @hydra.main(config_name=...) found in {SCRIPTS[app]}"
    assert CONFIGS["pebs-export"] is None and CONFIGS["pebs-report"] is None  # argparse apps


def test_the_readme_keeps_the_two_commands_verbatim():
    readme = (ROOT / "README.md").read_text()
    assert "bash scripts/setup.sh && .venv/bin/pebs-demo\n" in readme
    assert "bash scripts/setup.sh && .venv/bin/python -m pytest\n" in readme  # .ci/run runs it verbatim


@pytest.fixture(scope="module")
def hydra_configs():
    import pebs.cli.maps  # noqa: F401  (stores maps_schema)
    import pebs.config  # noqa: F401  (stores the apps' schemas)
    import pebs.players  # noqa: F401  (stores the players' and algorithms' schemas)
    from pebs.cli.common import CONFIG_PATH

    with initialize_config_dir(config_dir=CONFIG_PATH, version_base=None):
        yield


@pytest.mark.parametrize("where,name,arguments", DISTINCT, ids=[f"{w.split(',')[0]} {n}" for w, n, _ in DISTINCT])
def test_documented_command_composes(hydra_configs, where, name, arguments):
    assert name in SCRIPTS, f"{where}: {name} is not a console script; known: {', '.join(sorted(SCRIPTS))}"
    config_name = CONFIGS[name]
    if config_name is None:
        pytest.skip(f"{name} is not a Hydra app")
    cfg = compose(config_name=config_name, overrides=first_of_each_sweep(arguments))
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
