# pebs-bench settings (schema: pebs.config.BenchConfig).
defaults:
  - bench_schema
  - _self_

target: env                 # what to measure: env | train | player
train_epochs: 3             # target=train: timed epochs after the buffer holds train.min_buffer
train_warmup_epochs: 1      # target=train: untimed epochs before them (torch.compile, caches)
steps: 200                  # batched env steps timed per repeat (after warm-up)
warmup: 10                  # batched steps before timing (compilation, caches)
repeats: 5                  # timed repeats (env and naive loop in turn); medians are reported
naive_env_steps: 256        # env-steps of the naive shapely/skimage/scipy loop per repeat, in turn with the env (0 skips it)
turns: 8                    # slices a repeat: the env and the naive loop alternate, so both see the machine as it is
out: null                   # also write the JSON result to this file
player_batch: 64            # target=player: sub-envs, i.e. decisions per call of the player
opponent: rash              # target=player: the scripted evader it plays against
baseline: rls               # target=player: the pursuer timed in turn with it (null: none)
