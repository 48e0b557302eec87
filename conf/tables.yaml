# pebs-tables: every row of one of the paper's tables from one command (schema:
# pebs.config.TablesAppConfig). Trains each row's method per seed, evaluates each row the way
# the table does, writes table_<T>.md/.csv/.tex with the paper's numbers beside ours.
#   pebs-tables table=III scale=quick seeds=3
#   pebs-tables table=all scale=quick seeds=3        # every table, each training once
#   pebs-tables table=crossplay scale=quick
#   pebs-tables table=III scale=paper launcher=submitit_slurm "launcher_overrides=['hydra.launcher.partition=gpu']"
defaults:
  - tables_app_schema
  - _self_

table: III                  # I | II | III | IV | crossplay | all (every table, each training shared; imports Table IV's maps if missing)
scale: quick                # smoke (tests, minutes) | quick (this CPU: pebs_quick per method) | paper (pebs_paper, GPU)
seeds: 1                    # training seeds per method (0 .. seeds-1)
methods: null               # null: the table's methods; or a subset, e.g. [sac_mlp,sac_pebs]
sac_method: sac_mlp         # Table I's SAC row (the paper reports its best SAC state representation)
eval_seed: 7                # evaluation seed of every row: the same episodes for every method
episodes: null              # episodes per evaluation job (null: smoke 4, quick/paper 200, Table IV one per map)
map_set: runs/maps/gibson   # Table IV: the maps imported by pebs-maps source=gibson out=runs/maps/gibson
launcher: joblib            # the jobs' Hydra launcher: joblib | basic | submitit_slurm | submitit_local
parallel_jobs: 1            # joblib: jobs at once (each gets cores / parallel_jobs numba and torch threads)
launcher_overrides: []      # passed to every job sweep, e.g. "launcher_overrides=['hydra.launcher.timeout_min=600']" (quoted: each holds an =)
phases: [train, eval]       # the phases to run; [] only writes the tables (and publishes) from what is finished
results: null               # a folder to publish into as jobs finish, e.g. results/quick (players, curves, eval.json, tables, manifest.json, report.html); what it holds counts as finished

hydra:
  run:
    dir: runs/tables/${table}_${scale}   # the same command finds its earlier work here
