# @package _global_
# Table I, RLS column: RLS against the static, greedy (full visibility) and rash evaders.
#   pebs-eval experiment=table1_rls
# The greedy evader needs full visibility; the evaluator switches it on for that job.
defaults:
  - override /pursuer: rls

eval:
  episodes: 200             # episodes per row

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      evader: static,greedy,rash
