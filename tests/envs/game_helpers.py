"""Helpers shared by the PettingZoo and Gymnasium tests: a small game and the committed player."""

import warnings
from pathlib import Path

# the resolution the committed player was trained at; two small polygons; short games
SMALL_GAME = dict(resolution=64, pool_size=2, n_reflex=5, max_steps=10)
LEARNED_PLAYER = Path(__file__).resolve().parents[2] / "results" / "quick" / "players" / "sac_pebs_seed0"


def user_warnings(caught: list[warnings.WarningMessage], ignore: tuple[str, ...] = ()) -> list[str]:
    """The UserWarnings (PettingZoo's and Gymnasium's checks raise those) among ``caught``,
    but those whose message holds one of ``ignore``."""
    messages = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    return [m for m in messages if not any(part in m for part in ignore)]
