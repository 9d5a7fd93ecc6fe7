# The checks of `make lint`, before each commit: `.venv/bin/pre-commit install` once, then
# `git commit` runs them (`pre-commit run --all-files` on demand). Local hooks use the project's
# own pinned tools in .venv (pyproject's dev extra), so nothing is downloaded and the versions
# are CI's.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (src/graspnet2, [tool.mypy])
        entry: .venv/bin/mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: import-contract
        name: layer contract (lint-imports)
        entry: .venv/bin/lint-imports
        language: system
        types: [python]
        pass_filenames: false
