# Greedy pursuer (SPEC §5): steps along the geodesic towards the evader. Needs
# env.full_visibility=true. Schema: pebs.baselines.pursuers.GreedyPursuer.Params.
defaults:
  - greedy_schema
  - _self_

_target_: pebs.baselines.pursuers.GreedyPursuer
name: greedy
n_headings: 32              # headings simulated when a straight step cannot follow the path (count)
