# pebs-bench: throughput of the env (and later of training). Last stdout line is JSON.
#   pebs-bench env.batch_size=256 env.n_vertices=40 bench.steps=200
#   pebs-bench bench.target=train experiment=pebs_quick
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

hydra:
  run:
    dir: runs/bench/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/bench-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
