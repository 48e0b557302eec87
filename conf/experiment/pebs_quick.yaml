# @package _global_
# SAC-PEBS on the CPU: 64x64 images, the curriculum compressed (5 -> 20 reflex vertices in
# 4 stages), with decisions every 6 moves, scripted experts in half the games and imitation
# of them (the cloning gradient also trains the belief, algo.imitation_into_belief), the
# planner as the pursuer's expert, and players that decide every move once trained, their
# target points walked to along the shortest path (train.play_steering); 30 to 60 minutes on
# a 2-core machine (docs/algorithms.md: why each; docs/notes/: the measurements).
#   pebs-train experiment=pebs_quick
#   pebs-train experiment=pebs_quick pursuer@expert_pursuer=rls   (the expert before issue 17)
defaults:
  - override /pursuer@expert_pursuer: planner   # the cloned pursuer expert: SR vs rash 0.230 with RLS, 0.375 with it (docs/notes/2026-12-16-what-makes-the-pursuer-learn.md)
env:
  batch_size: 32            # sub-envs collecting
  resolution: 64            # 64x64 images
  pool_size: 256            # training polygons per curriculum stage
  action_repeat: 6          # players decide every 6 moves (docs/algorithms.md: why); T still counts moves
  exploration_reward: 1.0   # pursuer shaping: share of W cleared for the first time in an episode
algo:
  imitation_weight: 1.0     # behaviour cloning of the experts' actions (the planner pursuer's, the rash evader's)
device: cpu                 # models and updates on the CPU
train:
  epochs: 200               # 4 curriculum stages of 50 epochs
  frames_per_epoch: 1024    # decisions per epoch (32 sub-envs x 32), 6 moves each
  updates_per_epoch: 64     # updates per learner per epoch
  batch_size: 64            # replay batch
  buffer_size: 100000       # replay capacity per learner
  min_buffer: 2048          # transitions before the first update
  curriculum_every: 50      # epochs per stage
  eval_every: 10            # epochs between evaluations
  eval_episodes: 30         # episodes per evaluation (learned vs learned)
  checkpoint_every: 10      # epochs between checkpoints
  expert_share: 0.25        # a quarter of the games vs a scripted expert per learner (rash evader / planner pursuer)
  play_action_repeat: 1     # trained every 6 moves, the players decide every move when they play (pebs-eval): SR vs rash 0.38 -> 0.63 (docs/notes/2026-12-16-what-makes-the-pursuer-learn.md)
  compile: true             # torch.compile what a learner's updates declare (sac_pebs: its belief encoder; about 30 s once; docs/speed.md)
  play_steering: geodesic   # ... and walk to their target points along the shortest path: SR vs rash 0.63 -> 0.71 (docs/notes/2026-12-16-what-makes-the-pursuer-learn.md)
