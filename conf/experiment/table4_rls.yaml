# @package _global_
# Table IV baseline: RLS against the rash evader on the real Gibson floor plans.
#   pebs-maps source=gibson out=runs/maps/gibson      (once: imports the 190 plans)
#   pebs-eval experiment=table4_rls
defaults:
  - override /pursuer: rls
  - override /evader: rash

env:
  map_set: runs/maps/gibson # a pebs-maps directory (its index.json)
  polygon_order: sequential # episode k plays on map k % (number of maps)
  batch_size: 50            # sub-envs per round

eval:
  episodes: 372             # two episodes per imported map (186 maps)
