"""Helpers shared by the training tests."""

import torch

from pebs.envs.pursuit_evasion import make_env


def got_gradient(module: torch.nn.Module) -> bool:
    """Whether a backward pass left a non-zero gradient on some parameter of ``module``."""
    return any(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in module.parameters())


def small_test_env(batch_size: int = 2):
    """A few unseen smoke-size test polygons in order (64x64, 20 moves), to play a trained player in."""
    return make_env(
        batch_size=batch_size,
        pool_size=batch_size,
        resolution=64,
        n_vertices=20,
        n_reflex=5,
        split="test",
        polygon_order="sequential",
        max_steps=20,
    )


def assert_same_training_state(a, b):
    """Two trainers' learners hold equal parameters and Adam states (moments and steps)."""
    for agent, learner in a.learners.items():
        restored = b.learners[agent]
        for (name, x), (_, y) in zip(learner.state_dict().items(), restored.state_dict().items()):
            assert torch.equal(x, y), name
        for key, optimizer in learner.optimizers.items():
            sa, sb = optimizer.state_dict()["state"], restored.optimizers[key].state_dict()["state"]
            assert sa.keys() == sb.keys() and len(sa) > 0, key
            for index in sa:
                for field in ("exp_avg", "exp_avg_sq", "step"):
                    assert torch.equal(sa[index][field], sb[index][field])
