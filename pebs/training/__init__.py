"""Training: the trainer and the parts it wires together.

- :mod:`pebs.training.trainer`: :class:`Trainer` (env, collector, learners, buffers) and one
  :meth:`~Trainer.run_epoch`; :func:`run_training`, what ``pebs-train`` runs;
- :mod:`pebs.training.experts`: where scripted experts play or label in a batch, what a
  cloning learner stores;
- :mod:`pebs.training.curriculum`: the polygon curriculum's stages;
- :mod:`pebs.training.logs`: loggers, per-episode returns, ``progress.json``;
- :mod:`pebs.training.schedule`: the two-step expert schedule (``train.schedule=two_step``).

The checkpoint format, written here and read by the players, is :mod:`pebs.checkpoints`;
what a learner declares to the trainer is :mod:`pebs.losses.base`. Imported lazily, so
that ``pebs.training.schedule`` loads without TorchRL's collectors.
"""


def __getattr__(name):
    if name in ("Trainer", "Epoch", "run_training", "RUN_CONFIG"):
        from pebs.training import trainer

        return getattr(trainer, name)
    raise AttributeError(f"module 'pebs.training' has no attribute {name!r}")


__all__ = ["Trainer", "Epoch", "run_training", "RUN_CONFIG"]
