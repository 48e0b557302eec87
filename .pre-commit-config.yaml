# pre-commit install  (then every commit is linted and formatted as CI checks it)
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7  # the ruff pinned in pyproject.toml's test extra
    hooks:
      - id: ruff-check
        args: [--fix]
      - id: ruff-format
