# pebs-train schedule (schema: pebs.config.TrainConfig).
defaults:
  - train_schema
  - _self_

epochs: 600                 # one epoch = frames_per_epoch env-steps + updates_per_epoch updates
frames_per_epoch: 2048      # env-steps per epoch (multiple of env.batch_size)
updates_per_epoch: 64       # gradient updates per learner per epoch
batch_size: 128             # replay batch (transitions)
buffer_size: 200000         # replay capacity per learner (transitions)
min_buffer: 2048            # transitions before the first update
curriculum_start: 5         # reflex vertices at the start (SPEC §4)
curriculum_increment: 5     # added every curriculum_every epochs
curriculum_every: 200       # epochs per stage
curriculum_max: 20          # final reflex vertices
eval_every: 20              # epochs between evaluations (0: never)
eval_episodes: 50           # episodes per evaluation
checkpoint_every: 20        # epochs between checkpoints
keep_checkpoints: 3         # newest checkpoints kept
expert_share: 0.0           # share of sub-envs where each learner meets its scripted expert (expert_pursuer / expert_evader)
demonstration_games: true   # a cloning learner (algo.imitation_weight > 0) whose opponent does not learn (frozen, scripted): its own expert plays its side in expert_share of the sub-envs, its demonstrations
expert_labels: false        # DAgger: in the games a cloning learner plays itself, its expert (expert_<side>) labels each of its states with the action it would take; the cloning loss fits those too
imitation_anneal_from: null # share of train.epochs after which a cloning learner's algo.imitation_weight falls linearly to 0 at the last epoch (the experts keep playing); null: constant
play_action_repeat: null    # moves per decision of the trained players when they play (pebs-eval, pebs-tables, pebs-demo); null: env.action_repeat, as trained
play_steering: straight     # how the trained players' target points are played (saved in the checkpoints): straight, as trained | geodesic, a waypoint walked to along the shortest path
seed: 0                     # torch / numpy / env seed
compile: false              # torch.compile what each learner's updates declare (sac_pebs: the belief encoder; ~30 s once, then faster updates)
csv: true                   # CSV logger
wandb: true                 # W&B logger
wandb_mode: offline         # offline (no network) | online | disabled
wandb_project: pebs         # W&B project
tensorboard: true           # TensorBoard logger (tensorboard --logdir runs: every run, scalars named as in the CSV)
progress: true              # progress bar with ETA
plots: true                 # learning curves + belief figure
schedule: self_play         # self_play | two_step: the evader learns vs expert_pursuer, then a pursuer vs it frozen, then both
stage_shares: [0.25, 0.25, 0.5]  # two_step: share of train.epochs per stage (each stage runs the curriculum in its length)
