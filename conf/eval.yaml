# pebs-eval: a pursuer against an evader on unseen test polygons; prints a table row and
# writes eval.json (SR, CT, std, 95 % CIs, per-episode records, resolved config).
#   pebs-eval pursuer=rls evader=rash eval.episodes=200
#   pebs-eval -m evader=static,greedy,rash            (joblib launcher, 2 jobs)
#   pebs-eval -m hydra/launcher=slurm evader=...      (submitit, Slurm)
defaults:
  - eval_app_schema
  - env: default
  - pursuer: rls
  - evader: rash
  - eval: default
  - _self_
  - experiment: null        # a preset from conf/experiment/, e.g. experiment=table1_rls
  - override hydra/launcher: joblib

env:
  batch_size: 50            # sub-envs per round
  split: test               # unseen polygons, disjoint from training
  n_reflex: 15              # reflex vertices drawn in [15, 20] (SPEC §4 test set)
  n_reflex_max: 20
  pool_size: 100            # test polygons
  polygon_order: sequential # episode k plays on test polygon k % pool_size

hydra:
  run:
    dir: runs/eval/${pursuer.name}_vs_${evader.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/eval-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${pursuer.name}_vs_${evader.name}
  launcher:
    n_jobs: 2               # parallel local jobs (one per core)
  callbacks:
    summary:
      _target_: pebs.cli.eval.MultirunSummary
