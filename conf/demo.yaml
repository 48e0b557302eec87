# pebs-demo, the main job: the committed PEBS pursuer (results/quick/players/), RLS and the
# planner against the rash evader on unseen polygons and Gibson maps; GIFs, a table, Fig. 3
# and demo.html in the run dir. demo.train=true also trains the smoke preset (a few minutes).
# Schema and the meaning of every key: pebs.config.DemoConfig.
defaults:
  - demo_app_schema
  - env: default
  - _self_

env:                        # the env of Fig. 3's snapshot (the games use pebs-eval's test set)
  batch_size: 1             # one game
  pool_size: 1              # one polygon
  resolution: ${demo.resolution}  # the games' raster size (the committed player's)

demo:
  player: results/quick/players/sac_pebs_seed0
  pursuers: [learned, rls, planner]
  evader: rash
  games: 24                 # per pursuer and setting
  seed: 7                   # the benchmark's eval seed
  train: false              # true: also the smoke training and its evaluation (a few minutes)

hydra:
  run:
    dir: runs/demo/${now:%Y-%m-%d_%H-%M-%S}
