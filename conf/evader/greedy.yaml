# Greedy evader (SPEC §5): the candidate step farthest (geodesic) from the pursuer after the
# pursuer's best reply; ties go out of its sight. Needs env.full_visibility=true.
# Schema: pebs.baselines.evaders.GreedyEvader.Params.
defaults:
  - greedy_schema
  - _self_

_target_: pebs.baselines.evaders.GreedyEvader
name: greedy
n_headings: 32              # candidate headings, evenly spaced (count)
step_fractions: [1.0, 0.5]  # candidate step lengths (fractions of env.step_length)
tie_tolerance: 1.0e-9       # scores this close to the best are tied (unit-square units)
