# pebs-demo, the main job: one short episode with random players (the paper's Fig. 3:
# the three image channels of both players), then a short training (the smoke preset) and
# an evaluation of its pursuer against the rash evader, all in the run dir.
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
  train: true               # also train (smoke preset) and evaluate
  train_preset: smoke       # conf/experiment preset trained
  eval_episodes: 20         # evaluation episodes on unseen test polygons

hydra:
  run:
    dir: runs/demo/${now:%Y-%m-%d_%H-%M-%S}
