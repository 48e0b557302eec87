# Random pursuer (SPEC §5), the floor of every table: targets uniform in the unit square,
# each kept for a few steps so it travels. Schema: pebs.baselines.pursuers.RandomPursuer.Params.
defaults:
  - random_schema
  - _self_

_target_: pebs.baselines.pursuers.RandomPursuer
name: random
hold_steps: 10              # steps each random target is kept (steps)
