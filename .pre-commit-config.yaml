# pre-commit (pip install pre-commit && pre-commit install): ruff and the fast test tier before
# every commit, with the project's own venv (run `make setup` first).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff
        entry: .venv/bin/python -m ruff check
        language: system
        types: [python]
      - id: fast-tests
        name: fast tests
        entry: make test-fast
        language: system
        pass_filenames: false
        always_run: true
