# pebs-tables-job: one job (training or evaluation) of a pebs-tables run, by name; pebs-tables
# launches these as a Hydra multirun (schema: pebs.config.TablesJobAppConfig).
defaults:
  - tables_job_app_schema
  - _self_

run: ???                    # the pebs-tables run dir (holds jobs.json)
job: ???                    # the job's name in jobs.json

hydra:
  run:
    dir: ${run}/job/${job}
  sweep:
    dir: ${run}/jobs
    subdir: ${job}
