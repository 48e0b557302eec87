# A pursuer that plans on its own exact contaminated region (pebs.baselines.planner): scores
# viewpoints (reflex corners, triangle centroids, pixels of C) by the pixels of C they clear per
# move, with lookahead on the env's own region update; chases with RLS's lion's strategy.
# Schema: pebs.baselines.planner.PlannerPursuer.Params.
defaults:
  - planner_schema
  - _self_

_target_: pebs.baselines.planner.PlannerPursuer
name: planner
lookahead: 1                # viewpoints planned after the first (0: the best clearing rate now)
beam: 6                     # viewpoints expanded at each level of the plan
randomisation: 0.1          # choose among viewpoints scoring >= (1 - this) x the best: 0 greedy, 1 any (seeded)
recontaminated_weight: 0.1  # value of a pixel cleared earlier this round and contaminated again (an unseen one: 1)
region_samples: 0           # pixels of C added as viewpoints per plan (0: only when no fixed viewpoint sees what is needed)
replan_every: 0             # moves after which the target is re-planned anyway (0: on arrival only)
inset_px: 1.0               # how far into W the reflex-corner viewpoints sit (pixels)
n_headings: 32              # headings simulated when a straight step cannot follow the path (count)
path_samples: 16            # points of the lion's path tried when a corner blocks the straight step (count)
stuck_steps: 3              # moves without progress before the target is dropped (steps)
max_polygons: 256           # polygons whose viewpoints are kept in memory
round_memory: true          # false: forget what this round cleared (every pixel of C counts as never cleared): the planner without memory
