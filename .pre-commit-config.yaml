# The checks CI runs before the tests (.ci/run), as local hooks: they use the tools of the
# project's own environment (`pip install -e ".[test]"`, and `npm ci` for the page's linter),
# since remote hook repositories cannot be fetched everywhere the project is built.
# Install once with `pre-commit install` (pre-commit itself: `pip install pre-commit`).
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check
        language: system
        types: [python]
      - id: mypy
        name: mypy (model, server, validation)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: page-lint
        name: lint the page's scripts
        entry: npm run --silent lint
        language: system
        pass_filenames: false
        files: ^frontend_assets/.*\.js$
        exclude: ^frontend_assets/vendor/
