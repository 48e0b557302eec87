# pebs-eval settings (schema: pebs.config.EvalConfig).
defaults:
  - eval_schema
  - _self_

episodes: 200               # episodes played
seed: 0                     # seed of start positions and players' randomness
out: null                   # JSON results (default: eval.json in the run dir)
record: 0                   # episodes written as GIF + Fig. 5 strip
record_snapshots: 5         # snapshots per strip
progress: true              # progress bar
wandb: false                # one W&B run per job
wandb_project: pebs         # W&B project
wandb_mode: offline         # offline (no network) | online | disabled
paper_table: null          # a multirun pools seeds per match-up and prints this paper table beside (I, II, III, IV)
pool_ignore: []             # a multirun also pools learned runs whose training setups differ only in these keys, e.g. [train.demonstration_games]
