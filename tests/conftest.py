"""What the tests share: composing a config of ``conf/`` as an app does, and running an app
as a user types it. Tests marked ``slow`` (trainings, apps run in a subprocess, long rollouts)
are left out of the fast tier, ``pytest -m "not slow"``; plain ``pytest`` runs everything."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from pebs.cli.common import CONFIG_PATH

BIN = Path(sys.executable).parent  # the venv's console scripts (pebs-train, pebs-eval, ...)
# no evaluation during training and no plots: for tests that read neither
QUIET = ("train.eval_every=0", "train.plots=false")


@pytest.fixture(scope="session")
def compose_config():
    """``compose_config(*overrides, config_name=None, config_dir=CONFIG_PATH)``: the config an
    app with ``config_name`` composes from ``overrides`` (no name: the overrides alone, e.g.
    ``"+pursuer=rls"``), with every schema registered, so a misspelt key raises here."""
    import pebs.config  # noqa: F401  (the apps' schemas)
    import pebs.players  # noqa: F401  (the players' and algorithms' schemas)

    def compose_config(*overrides, config_name=None, config_dir=CONFIG_PATH):
        with initialize_config_dir(config_dir=str(config_dir), version_base=None):
            return compose(config_name=config_name, overrides=list(overrides))

    return compose_config


@pytest.fixture(scope="session")
def smoke_config(compose_config):
    """``smoke_config(*overrides, quiet=False)``: pebs-train's config for ``experiment=smoke``
    and then ``overrides``; ``quiet`` adds :data:`QUIET` (no evaluation during training, no plots)."""

    def smoke_config(*overrides, quiet=False):
        return compose_config("experiment=smoke", *(QUIET if quiet else ()), *overrides, config_name="train")

    return smoke_config


@pytest.fixture(scope="session")
def run_cli():
    """``run_cli(app, *arguments, cwd=None, timeout=300)``: the finished subprocess (text
    stdout and stderr) of the venv's console script ``app``. The user's debugging switches
    (``PEBS_DEBUG``, ``HYDRA_FULL_ERROR``) are off: tests check that errors come without a traceback."""

    def run_cli(app, *arguments, cwd=None, timeout=300):
        env = dict(os.environ, HYDRA_FULL_ERROR="0")
        env.pop("PEBS_DEBUG", None)
        return subprocess.run(
            [str(BIN / app), *arguments], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
        )

    return run_cli
