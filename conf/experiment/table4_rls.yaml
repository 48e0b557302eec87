# @package _global_
# Table IV baseline: RLS against the rash evader on the real Gibson floor plans, over three
# eval seeds (one episode per imported map each), pooled (pooled.md in the sweep dir).
#   pebs-maps source=gibson out=runs/maps/gibson      (once: imports the 190 plans)
#   pebs-eval experiment=table4_rls
defaults:
  - override /pursuer: rls
  - override /evader: rash

env:
  map_set: runs/maps/gibson # a pebs-maps directory (its index.json)
  polygon_order: sequential # episode k plays on map k % (number of maps)
  batch_size: 62            # sub-envs per round (186 maps = 3 rounds)

eval:
  episodes: 186             # episodes per job: one per imported map (186 of the 190 plans)
  paper_table: IV           # the paper's Table IV (it has no RLS row: the columns stay empty)

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      eval.seed: 0,1,2      # start positions and players' randomness, one job each
