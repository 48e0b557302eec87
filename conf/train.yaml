# pebs-train: self-play SAC-PEBS with the polygon curriculum.
#   pebs-train experiment=pebs_quick            (CPU, 64x64, 30-60 min on 2 cores)
#   pebs-train experiment=pebs_paper            (128x128, the paper's schedule, device=cuda)
#   pebs-train pursuer=rls                      (expert step 1: the evader learns against RLS)
#   pebs-train train.expert_share=0.25 evader@expert_evader=static   (a quarter of the games vs experts)
#   pebs-train resume=true hydra.run.dir=RUN    (continue a killed run)
defaults:
  - train_app_schema
  - env: default
  - algo: sac_pebs
  - pursuer: learned
  - evader: learned
  - pursuer@expert_pursuer: rls   # the evader learner's expert opponent (train.expert_share > 0)
  - evader@expert_evader: rash    # the pursuer learner's expert opponent
  - train: default
  - _self_
  - experiment: null        # a preset from conf/experiment/

env:
  batch_size: 32            # sub-envs collecting in parallel
  pool_size: 64             # training polygons per curriculum stage

device: cpu                 # models and updates: cpu | cuda
resume: false               # continue from the run dir's latest checkpoint
start_fresh_if_missing: false  # resume=true without a checkpoint: start fresh rather than fail

hydra:
  run:
    dir: runs/train/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/train-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
