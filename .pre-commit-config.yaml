# The same checks as `make check` (and so `make test` and CI), run on each commit:
#   .venv/bin/pre-commit install
# Local hooks use the project's pinned tools in .venv (`make venv`), so nothing is fetched.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
      - id: import-contracts
        name: import-linter (floor plan)
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy
        name: mypy (app/core, app/deform, app/io)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
