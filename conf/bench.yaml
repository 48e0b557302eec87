# pebs-bench: throughput of the env (and later of training). Last stdout line is JSON.
defaults:
  - bench_app_schema
  - env: default
  - bench: default
  - _self_

hydra:
  run:
    dir: runs/bench/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/bench-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
