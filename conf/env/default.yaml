# The batched pursuit-evasion env (schema: pebs.config.EnvConfig). Units: the polygon is
# normalised into the unit square, so lengths are fractions of its side.
defaults:
  - env_schema
  - _self_

batch_size: 64              # sub-envs stepped together (B)
n_vertices: 40              # vertices of each random polygon
n_reflex: 15                # reflex vertices of each random polygon (curriculum stage)
n_reflex_max: null          # if set, each polygon draws its reflex count in [n_reflex, n_reflex_max]
split: train                # polygon seed stream: train | test (disjoint streams)
pool_size: 64               # random polygons generated per stage (sub-envs draw from the pool)
polygon_order: random       # random: each reset draws a pool polygon; sequential: cycle in order
polygon_file: null          # one polygon file (JSON list / GeoJSON / WKT) for every sub-env
map_set: null               # a directory written by pebs-maps (its index.json)
resolution: 128             # raster size R, pixels per side
step_length: 0.025          # maximum step v per time step (units); calibrated on RLS, see docs/players.md
capture_radius: 0.03        # capture distance c (units), c >= v
max_steps: 150              # episode timeout T (steps)
action_repeat: 1            # moves per env.step, each action held that long (training: decision interval)
steering: straight          # each move towards the target: straight (SPEC §2) | geodesic (along the shortest path in W; sac_pebs_waypoint)
full_visibility: false      # each player always observes the other
hidden_start: true          # players start out of each other's sight
min_start_distance: 0.2     # minimum start distance (units; Euclidean, hence geodesic too)
reveal_radius_px: 2.0       # contaminated disk around a seen opponent (pixels)
self_radius_px: 2.0         # own-position disk in the image (pixels)
window_halo_px: 1.0         # pixels along sight lines past reflex corners kept contaminated (pixels)
growth_margin_px: 1.0       # growth per step beyond v*R that keeps the region conservative (pixels)
capture_reward: 1.0         # pursuer reward on the capture step (evader: the negative)
time_penalty: 0.006666666666666667  # pursuer reward -time_penalty on every other step (1/T)
clearing_reward: 0.0        # pursuer reward per share of the free space its contaminated region shrank (0: off)
exploration_reward: 0.0     # pursuer reward per share of the free space cleared for the first time in an episode (0: off)
seed: 0                     # polygon stream and start-position seed
device: cpu                 # device of the output tensors: cpu | cuda
