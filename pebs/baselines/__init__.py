"""Scripted players (RLS, the planner, greedy, rash, static, random) and learned players from checkpoints.

Importing the package registers the scripted players and stores their Hydra schemas.
"""

from pebs.baselines import evaders, planner, pursuers  # noqa: F401  (register the scripted players)
