"""Compile the numba kernels once into numba's cache, so the first game does not pay for it.

The geometry, raster and image kernels are compiled on first use and cached in
``pebs/world/__pycache__``, ``pebs/envs/__pycache__`` and ``pebs/baselines/__pycache__``
(``cache=True``). A fresh clone has no cache, so its first
``pebs-demo`` spent about 90 of its 180 s compiling on 2 cores. ``scripts/setup.sh`` runs
``python -m pebs.warmup`` after it installs: two short games each of RLS and the planner
against the rash evader, at the resolution the committed players use. Between them they
reach every kernel a game calls: the env's step, the images, and the geodesics the scripted
players and the learned players' steering walk with. The kernels are compiled per argument
type, not per value, so any resolution, polygon or map set reuses them.
"""

from __future__ import annotations

import time


def warm_up(resolution: int = 64) -> float:
    """Play the warm-up games; returns their wall time in seconds."""
    from pebs.baselines.scripted import make_player
    from pebs.config import EnvConfig
    from pebs.envs.pursuit_evasion import make_env
    from pebs.evaluation import play_episodes

    start = time.perf_counter()
    config = EnvConfig(
        batch_size=2, pool_size=2, resolution=resolution, split="test", polygon_order="sequential", max_steps=12
    )
    env = make_env(config)
    for pursuer in ("rls", "planner"):
        players = [
            make_player(agent, name, env.base_env.bank, env.base_env.config)
            for agent, name in (("pursuer", pursuer), ("evader", "rash"))
        ]
        play_episodes(env, *players, episodes=2, seed=0, progress=False)
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"pebs: compiled the game's kernels into numba's cache in {warm_up():.0f} s")
