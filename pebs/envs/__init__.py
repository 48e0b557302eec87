"""The game as a TorchRL env: its compiled dynamics, the batched env and its transforms.

The world it is played in (polygons, exact geometry, rasters, geodesics) is :mod:`pebs.world`.
``pebs.envs.make_env(**overrides)`` builds the env with its image transform (imported
lazily, so that ``pebs.envs`` loads without TorchRL). :mod:`pebs.envs.pettingzoo` and
:mod:`pebs.envs.gymnasium` present the game to PettingZoo and Gymnasium (imported on demand;
the latter registers ``pebs/Evader-v0`` and ``pebs/Pursuer-v0``).
"""


def __getattr__(name):
    if name in ("make_env", "PursuitEvasionEnv", "AGENTS"):
        from pebs.envs import pursuit_evasion

        return getattr(pursuit_evasion, name)
    raise AttributeError(f"module 'pebs.envs' has no attribute {name!r}")


__all__ = ["make_env", "PursuitEvasionEnv", "AGENTS"]
