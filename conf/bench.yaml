# pebs-bench: throughput of the env, of training (bench.target=train) or of a scripted pursuer
# (bench.target=player). Last stdout line is JSON (docs/speed.md).
#   pebs-bench env.batch_size=256 env.n_vertices=40 bench.steps=200
#   pebs-bench bench.target=train experiment=pebs_quick
#   pebs-bench bench.target=player player=planner     (decisions/s at B = 64, RLS timed in turn)
defaults:
  - bench_app_schema
  - env: default
  - bench: default
  - algo: sac_pebs
  - pursuer: learned
  - evader: learned
  - pursuer@expert_pursuer: rls   # as in pebs-train (train.expert_share)
  - evader@expert_evader: rash
  - train: default
  - _self_
  - experiment: null        # a training preset, for bench.target=train

player: rls                 # bench.target=player: the registered scripted pursuer timed (player=planner)
player_params: {}           # bench.target=player: its parameters, e.g. +player_params.lookahead=2

hydra:
  run:
    dir: runs/bench/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/bench-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
