"""Play one PettingZoo game: the committed learned pursuer against random evader moves.

Nothing is trained. The pursuer is ``results/quick/players/sac_pebs_seed0`` (SAC-PEBS, exported
by pebs-export), played by :class:`pebs.envs.pettingzoo.ParallelPlayer`, which acts from the
env's own tensordict (the player's observation, images and the map); the evader samples its
action space. Run ``python examples/pettingzoo_loop.py`` (any working directory).
"""

from pathlib import Path

from pebs.envs.pettingzoo import ParallelPlayer, parallel_env

PURSUER = Path(__file__).resolve().parents[1] / "results" / "quick" / "players" / "sac_pebs_seed0"


def main(seed: int = 0, **env_overrides) -> str:
    """One game from ``reset(seed=seed)``; returns who won. ``env_overrides``: EnvConfig fields."""
    env = parallel_env(resolution=64, **env_overrides)  # the resolution the pursuer was trained at
    pursuer = ParallelPlayer(env, "pursuer", str(PURSUER))
    env.action_space("evader").seed(seed)
    observations, infos = env.reset(seed=seed)
    steps = 0
    while env.agents:
        actions = {"pursuer": pursuer.act(), "evader": env.action_space("evader").sample()}
        observations, rewards, terminations, truncations, infos = env.step(actions)
        steps += 1
    winner = "pursuer" if terminations["pursuer"] else "evader"
    print(f"the {winner} won after {steps} steps ({'capture' if winner == 'pursuer' else 'timeout'})")
    return winner


if __name__ == "__main__":
    main()
