# Rash evader (SPEC §5): frozen while hidden; when seen it flees down the dual tree rooted at
# the pursuer's triangle. Schema: pebs.baselines.evaders.RashEvader.Params.
defaults:
  - rash_schema
  - _self_

_target_: pebs.baselines.evaders.RashEvader
name: rash
child_choice: deepest       # child triangle fled to: deepest (longest centroid chain) | most_leaves | random
n_headings: 32              # headings simulated when a straight step cannot follow the path (count)
