# @package _global_
# A tiny training for tests and a first look (< 2 minutes on 2 cores); checkpoints often.
#   pebs-train experiment=smoke
env:
  batch_size: 8             # sub-envs
  resolution: 64            # 64x64 images
  pool_size: 6              # polygons per curriculum stage
  n_vertices: 20            # smaller polygons generate faster
  max_steps: 20             # short games: every sub-env finishes some, so returns are logged
algo:
  hidden: 64                # small actor / critic MLPs (a key every algorithm has)
train:
  epochs: 6                 # epochs
  frames_per_epoch: 64      # env-steps per epoch
  updates_per_epoch: 2      # updates per learner per epoch
  batch_size: 16            # replay batch
  buffer_size: 2000         # replay capacity
  min_buffer: 64            # updates start after the first epoch
  curriculum_every: 3       # one curriculum step along the way
  eval_every: 3             # two evaluations
  eval_episodes: 4          # tiny evaluation
  checkpoint_every: 2       # three checkpoints
  wandb: false              # CSV only
  progress: false           # quiet
