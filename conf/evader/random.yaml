# Random evader (SPEC §5): random walk, a target in a disk around it kept for a few steps.
# Schema: pebs.baselines.evaders.RandomEvader.Params.
defaults:
  - random_schema
  - _self_

_target_: pebs.baselines.evaders.RandomEvader
name: random
hold_steps: 10              # steps each random target is kept (steps)
radius: 0.2                 # radius of the disk the target is drawn from (unit-square units)
