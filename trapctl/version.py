"""trapctl's version, in a module of its own so that any layer can name it without importing
the package's front (``trapctl/__init__.py`` re-exports it). It equals ``project.version`` in
pyproject.toml (tests/test_imports.py checks)."""

__version__ = "0.1.0"
