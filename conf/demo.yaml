# pebs-demo: one short episode with random players; writes the three image channels of
# both players (the paper's Fig. 3) into the run dir.
defaults:
  - demo_app_schema
  - env: default
  - _self_

env:
  batch_size: 1             # one game
  pool_size: 1              # one polygon

demo:
  steps: 30                 # steps played before the snapshot
  out: fig3_images.png      # file name inside the run dir

hydra:
  run:
    dir: runs/demo/${now:%Y-%m-%d_%H-%M-%S}
