# @package _global_
# Table I, RLS column: RLS against the static, greedy (full visibility) and rash evaders,
# each row over three eval seeds (3 x 150 = 450 episodes), pooled and printed beside the
# paper's numbers with 95 % CIs (pooled.md in the sweep dir).
#   pebs-eval experiment=table1_rls
# The greedy evader needs full visibility; the evaluator switches it on for that job.
defaults:
  - override /pursuer: rls

eval:
  episodes: 150             # episodes per job (one row, one eval seed)
  paper_table: I            # the paper's Table I beside the pooled rows

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      evader: static,greedy,rash
      eval.seed: 0,1,2      # start positions and players' randomness, one job each
