# @package _global_
# SAC-PEBS at the paper's scale: 128x128 images, reflex 5 -> 20 (+5 every 200 epochs), GPU.
#   pebs-train experiment=pebs_paper
env:
  batch_size: 64            # sub-envs collecting
  resolution: 128           # 128x128 images (SPEC §1)
  pool_size: 256            # training polygons per curriculum stage
device: cuda                # models and updates on the GPU
train:
  epochs: 800               # 4 curriculum stages of 200 epochs
  frames_per_epoch: 4096    # env-steps per epoch
  updates_per_epoch: 128    # updates per learner per epoch
  batch_size: 256           # replay batch
  buffer_size: 500000       # replay capacity per learner
  min_buffer: 8192          # transitions before the first update
  curriculum_every: 200     # epochs per stage (paper)
  eval_every: 20            # epochs between evaluations
  eval_episodes: 100        # episodes per evaluation
  checkpoint_every: 20      # epochs between checkpoints
